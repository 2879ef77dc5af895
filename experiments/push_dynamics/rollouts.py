"""How well do several Push runs' slot-space heads roll out? Measured on eval splits by
``torchrl_compas.training.heads.rollout_errors``: imagined slots against copying, the reward and
the reward's change read on imagined slots (R^2), and the same on the re-encoded real frames.

    python experiments/push_dynamics/rollouts.py OUT.json --splits SPLIT [SPLIT ...] --runs RUN [RUN ...]

Outputs: OUT.json, ``results/trifinger-push-dynamics/rollouts.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from torchrl_compas.data import load_dataset
from torchrl_compas.pretrained import load_pretrained
from torchrl_compas.training.heads import encode_episodes, rollout_errors


@torch.no_grad()
def rollouts(out: str, splits: list[str], runs: list[str]) -> None:
    """Write each run's ``rollout_errors`` at 1, 3 and 5 steps on each split to ``out``."""
    report = {}
    for run in runs:
        t0 = time.perf_counter()
        model = load_pretrained(run)
        report[run] = {split: rollout_errors(model, encode_episodes(model, load_dataset(split)), (1, 3, 5))
                       for split in splits}  # fmt: skip
        report[run]["wall_s"] = time.perf_counter() - t0
    Path(out).write_text(json.dumps(report, indent=1))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=str, help="the JSON file to write")
    parser.add_argument("--splits", type=str, nargs="+", required=True, help="dataset folders (eval splits)")
    parser.add_argument("--runs", type=str, nargs="+", required=True, help="run folders (or saved models)")
    args = parser.parse_args(argv)
    rollouts(args.out, args.splits, args.runs)


if __name__ == "__main__":
    main()
