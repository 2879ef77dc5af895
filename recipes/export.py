"""``python recipes/export.py ...``: the ``compas-export`` command in a clone (``torchrl_compas.cli.export``,
whose docstring and ``--help`` say what it does)."""

from __future__ import annotations

from torchrl_compas.cli.export import main

if __name__ == "__main__":
    main()
