"""The library's commands, installed as console scripts (``pip install torchrl_compas[recipes]``):
``compas-train`` (Hydra; its configs ship in ``cli/config/``), ``compas-evaluate``,
``compas-export``, ``compas-plan`` and ``compas-collect`` (``torchrl_compas.data.cli``). In a clone,
``recipes/train.py`` and its siblings run the same ``main``. The top layer: nothing in the library
imports it."""
