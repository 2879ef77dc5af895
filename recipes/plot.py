"""Training curves of runs: ``python recipes/plot.py RUN_DIR [RUN_DIR ...] [--out curves.png]``.

    python recipes/plot.py runs/shapes-small-seed0                       # loss and validation curves
    python recipes/plot.py runs/a runs/b --tags train/loss_next_tokens val/hits_at_1 --out ab.png

Reads the CSV scalars a run logs (``RUN/logs/scalars/TAG.csv``); recipes/train.py writes the same
figure into the run folder at the end (``curves.png``). Needs matplotlib (``.[recipes]``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_compas.figures import curves_figure, save_figure

DEFAULT_TAGS = ("train/loss_reconstruction", "train/loss_next_tokens", "val/hits_at_1")


def main() -> None:
    parser = argparse.ArgumentParser(description="Plot the logged training curves of runs.")
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), help="logged scalar tags, one panel each")
    parser.add_argument("--out", type=Path, default=None, help="default: RUN/curves.png for one run, else curves.png")
    args = parser.parse_args()
    missing = [str(r) for r in args.runs if not (r / "logs" / "scalars").is_dir()]
    if missing:
        raise SystemExit(
            f"no CSV logs (RUN/logs/scalars) in {', '.join(missing)}: runs of recipes/train.py with logger=csv"
        )
    out = args.out or (args.runs[0] / "curves.png" if len(args.runs) == 1 else Path("curves.png"))
    print(f"curves: {save_figure(curves_figure(args.runs, args.tags), out)}")


if __name__ == "__main__":
    main()
