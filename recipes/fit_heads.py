"""Fit a trained run's planning heads (reward, slot-space dynamics) further on its frozen slots:
``python recipes/fit_heads.py RUN``.

    python recipes/fit_heads.py runs/trifinger_push-small-seed0      # writes runs/trifinger_push-small-seed0-heads
    python recipes/fit_heads.py RUN --steps 6000 --out runs/push-heads
    python recipes/fit_heads.py RUN --extra-train data/push-expert --extra-eval data/push-expert-eval   # more contacts

Both heads learn on detached slots during training, so this is the same objective run for longer
on the trained representation (:mod:`torchrl_compas.training.heads`): every train transition is
encoded once, transitions whose reward magnitude exceeds ``--max-abs-reward`` are left out
(TriFinger Push: a cube thrown out of the arena, up to metres from the goal, which the squared
error would otherwise fit first), and the heads are fitted with Adam. The eval split measures
them before and after (reward R^2, slot-space MSE against copying the slots).

Writes OUT (a run folder that recipes/plan.py and recipes/evaluate.py read): config.yaml,
checkpoint.pt with the new head weights (no optimiser state: it is not a run to resume), and
heads.json with the measurements.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_compas.data import load_dataset
from torchrl_compas.pretrained import from_checkpoint
from torchrl_compas.training.checkpoint import LATEST, load_checkpoint, save_checkpoint
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.heads import encode_transitions, fit_heads, head_errors


def main() -> None:
    parser = argparse.ArgumentParser(description="Fit a run's reward and slot-space heads on its frozen slots.")
    parser.add_argument("run", type=Path, help="a run folder of recipes/train.py")
    parser.add_argument("--out", type=Path, default=None, help="the run folder to write (default: RUN-heads)")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--max-abs-reward", type=float, default=None,
                        help="drop transitions with a larger |reward| (default: 0.3 on Push)")  # fmt: skip
    parser.add_argument("--extra-train", type=Path, nargs="+", default=[],
                        help="dataset folders whose transitions join the train split (e.g. expert data)")  # fmt: skip
    parser.add_argument("--extra-eval", type=Path, default=None,
                        help="a dataset folder the heads are also measured on, before and after")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.steps < 1 or args.batch_size < 1 or not args.lr > 0:
        raise SystemExit(f"--steps and --batch-size must be >= 1 and --lr > 0; got {args.steps}, "
                         f"{args.batch_size}, {args.lr}.")  # fmt: skip
    checkpoint = args.run / LATEST
    if not checkpoint.is_file():
        raise SystemExit(f"No checkpoint at {checkpoint}: is {args.run} a run folder of recipes/train.py?")
    saved = load_checkpoint(checkpoint)
    world_model = from_checkpoint(saved, source=str(checkpoint)).eval()
    cfg = saved["config"]
    limit = args.max_abs_reward
    if limit is None and cfg["env"]["name"] == "trifinger_push":
        limit = 0.3  # the farthest an arena position lies from the goal is ~0.26 m
    out = args.out or args.run.with_name(args.run.name + "-heads")
    if out.resolve() == args.run.resolve():
        raise SystemExit("--out must differ from RUN: the trained run is kept as it is.")

    t0 = time.perf_counter()

    def encoded(path) -> TensorDict:
        return encode_transitions(world_model, load_dataset(path), seed=args.seed, progress=True)

    train = torch.cat([encoded(dataset_path(cfg, "train")), *(encoded(p) for p in args.extra_train)])
    held = encoded(dataset_path(cfg, "eval"))
    extra = encoded(args.extra_eval) if args.extra_eval is not None else None
    report: dict = {"run": str(args.run), "steps": args.steps, "batch_size": args.batch_size, "lr": args.lr,
                    "max_abs_reward": limit, "extra_train": [str(p) for p in args.extra_train],
                    "train_transitions": train.shape[0]}  # fmt: skip
    if limit is not None:

        def kept(td: TensorDict) -> TensorDict:
            return td[td["reward"].abs().view(-1) <= limit]

        train, held = kept(train), kept(held)
        extra = None if extra is None else kept(extra)
    report["fitted_transitions"] = train.shape[0]
    report["before"] = head_errors(world_model, held)
    if extra is not None:
        report["extra_eval"], report["extra_eval_before"] = str(args.extra_eval), head_errors(world_model, extra)
    report["last_losses"] = fit_heads(world_model, train, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                                      seed=args.seed, progress=True)  # fmt: skip
    report["after"] = head_errors(world_model, held)
    if extra is not None:
        report["extra_eval_after"] = head_errors(world_model, extra)
    report["wall_s"] = time.perf_counter() - t0

    out.mkdir(parents=True, exist_ok=True)
    if (args.run / "config.yaml").is_file():
        shutil.copy2(args.run / "config.yaml", out / "config.yaml")
    state = {k: v for k, v in saved.items() if k not in ("optimizer", "scheduler", "rng")}
    state["model"] = world_model.state_dict()
    state["command"] = list(saved.get("command", [])) + [" ".join(["python", *sys.argv])]
    save_checkpoint(out / LATEST, state)
    (out / "heads.json").write_text(json.dumps(report, indent=2))
    for when in [w for w in ("before", "after", "extra_eval_before", "extra_eval_after") if w in report]:
        e = report[when]
        line = f"{when}: reward R^2 {e['reward_r2']:.3f} (RMSE {e['reward_rmse']:.4f})"
        if "dynamics_vs_copy" in e:
            line += f", slot-space MSE {e['dynamics_mse']:.4f} = {e['dynamics_vs_copy']:.2f} x copying the slots"
        split = f"{args.extra_eval}, {extra.shape[0]}" if when.startswith("extra") else f"eval split, {held.shape[0]}"
        print(line + f" ({split} transitions)")
    print(f"wrote {out} (checkpoint.pt, heads.json) in {report['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
