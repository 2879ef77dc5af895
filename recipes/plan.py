"""``python recipes/plan.py ...``: the ``compas-plan`` command in a clone (``torchrl_compas.cli.plan``,
whose docstring and ``--help`` say what it does)."""

from __future__ import annotations

from torchrl_compas.cli.plan import main

if __name__ == "__main__":
    main()
