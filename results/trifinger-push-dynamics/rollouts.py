"""The slot-space head's rollouts of several Push runs on eval splits, measured by
``torchrl_compas.training.heads.rollout_errors``: imagined slots against copying, the reward and
the reward's change read on imagined slots (R^2), and the same on the re-encoded real frames.

    python results/trifinger-push-dynamics/rollouts.py OUT.json SPLIT [SPLIT ...] -- RUN [RUN ...]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import torch

from torchrl_compas.data import load_dataset
from torchrl_compas.pretrained import load_pretrained
from torchrl_compas.training.heads import encode_episodes, rollout_errors


def main(out: str, splits: list[str], runs: list[str]) -> None:
    report = {}
    for run in runs:
        t0 = time.perf_counter()
        model = load_pretrained(run)
        report[run] = {split: rollout_errors(model, encode_episodes(model, load_dataset(split)), (1, 3, 5))
                       for split in splits}  # fmt: skip
        report[run]["wall_s"] = time.perf_counter() - t0
    Path(out).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    cut = sys.argv.index("--")
    main(sys.argv[1], sys.argv[2:cut], sys.argv[cut + 1 :])
