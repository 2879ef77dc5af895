"""``python recipes/train.py ...``: the ``compas-train`` command in a clone (``torchrl_compas.cli.train``,
whose docstring and ``--help`` say what it does)."""

from __future__ import annotations

from torchrl_compas.cli.train import main

if __name__ == "__main__":
    main()
