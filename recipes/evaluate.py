"""``python recipes/evaluate.py ...``: the ``compas-evaluate`` command in a clone (``torchrl_compas.cli.evaluate``,
whose docstring and ``--help`` say what it does)."""

from __future__ import annotations

from torchrl_compas.cli.evaluate import main

if __name__ == "__main__":
    main()
