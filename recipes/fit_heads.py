"""Fit a trained run's planning heads (reward, slot-space dynamics) further on its frozen slots:
``python recipes/fit_heads.py RUN``.

    python recipes/fit_heads.py runs/trifinger_push-small-seed0      # writes runs/trifinger_push-small-seed0-heads
    python recipes/fit_heads.py RUN --steps 6000 --out runs/push-heads
    python recipes/fit_heads.py RUN --extra-train data/push-expert --extra-eval data/push-expert-eval   # more contacts
    python recipes/fit_heads.py RUN --horizon 5       # fitted on 5-step rollouts, as a planner uses them
    python recipes/fit_heads.py RUN --horizon 3 --new-slot-head 3 128   # a fresh, larger slot-space head

Both heads learn on detached slots during training, so this is the same objective run for longer
on the trained representation (:mod:`torchrl_compas.training.heads`): every train episode is
encoded once (each frame's slot attention started at the previous frame's slots), episodes with
a reward magnitude above ``--max-abs-reward`` are left out (TriFinger Push: a cube thrown out of
the arena, up to metres from the goal, which the squared error would otherwise fit first), and
the heads are fitted with Adam. ``--horizon 1`` fits one-step transitions (what training does);
``--horizon H`` rolls the slot-space head out H steps from each window's first frame and fits the
imagined slots and the reward read on them (:func:`~torchrl_compas.training.heads.fit_heads_rollout`):
a planner scores H-step rollouts, and one-step fitting leaves their later steps unfitted. The eval
split measures the heads before and after: one step (reward R^2, slot-space MSE against copying
the slots) and rollouts of 1, 3 and 5 steps (imagined slots against the encoded frames, reward R^2
on imagined slots).

Writes OUT (a run folder that recipes/plan.py and recipes/evaluate.py read): config.yaml,
checkpoint.pt with the new head weights (no optimiser state: it is not a run to resume), and
heads.json with the measurements.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_compas.data import COMPASDataset, load_dataset
from torchrl_compas.io.files import write_text
from torchrl_compas.pretrained import build
from torchrl_compas.training.config import check_split, dataset_path
from torchrl_compas.training.heads import (
    encode_episodes,
    episode_transitions,
    fit_heads,
    fit_heads_rollout,
    head_errors,
    rollout_errors,
)
from torchrl_compas.training.runs import (
    RUN_ARTIFACTS,
    check_refit_finite,
    claim_run_dir,
    exported_files,
    load_trained,
    lock_run_dir,
    save_refitted_run,
    undone_on_failure,
)

HEADS_REPORT = "heads.json"
"""What this recipe writes beside the refitted run's checkpoint."""


def _slot_head_keys(world_model) -> set[str]:
    """The state-dict names of ``world_model``'s slot-space head tensors."""
    head = {id(t) for t in [*world_model.slot_dynamics.parameters(), *world_model.slot_dynamics.buffers()]}
    tensors = dict(world_model.named_parameters()) | dict(world_model.named_buffers())
    return {name for name, t in tensors.items() if id(t) in head}


def fresh_slot_head(description: dict, world_model, layers: int, width: int) -> tuple[dict, torch.nn.Module]:
    """The model ``description`` with a slot-space head of ``layers`` x ``width``, and that model
    with ``world_model``'s weights everywhere but in the new head (which starts as the copy)."""
    dynamics = description.get("model_config", {}).get("dynamics", {})
    if world_model.slot_dynamics is None or dynamics.get("kind") != "slots":
        raise SystemExit("--new-slot-head replaces the slot-space head, which this run has not (model.dynamics=slots).")
    description = copy.deepcopy(description)
    new = description["model_config"]["dynamics"]
    new["layers"], new["width"] = layers, width
    try:
        fresh = build(description)
    except ValueError as err:
        raise SystemExit(f"--new-slot-head {layers} {width}: {err}") from err
    old_head = _slot_head_keys(world_model)
    kept = {k: v for k, v in world_model.state_dict().items() if k not in old_head}
    result = fresh.load_state_dict(kept, strict=False)
    left = [k for k in result.missing_keys if k not in _slot_head_keys(fresh)]
    if left or result.unexpected_keys:
        raise RuntimeError(f"--new-slot-head: weights not carried over: {left + list(result.unexpected_keys)}")
    return description, fresh.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description="Fit a run's reward and slot-space heads on its frozen slots.")
    parser.add_argument("run", type=Path, help="a run folder of recipes/train.py or a folder of export.py")
    parser.add_argument("--out", type=Path, default=None, help="the run folder to write (default: RUN-heads)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace what --out holds (a run, earlier heads); else it is refused")  # fmt: skip
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--horizon", type=int, default=1,
                        help="fit on rollouts of this many steps (1: transitions, as training does)")  # fmt: skip
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--max-abs-reward", type=float, default=None,
                        help="drop episodes with a larger |reward| (default: 0.3 on Push)")  # fmt: skip
    parser.add_argument("--extra-train", type=Path, nargs="+", default=[],
                        help="dataset folders whose episodes join the train split (e.g. expert data)")  # fmt: skip
    parser.add_argument("--extra-eval", type=Path, default=None,
                        help="a dataset folder the heads are also measured on, before and after")  # fmt: skip
    parser.add_argument(
        "--new-slot-head",
        type=int,
        nargs=2,
        metavar=("LAYERS", "WIDTH"),
        default=None,
        help="a fresh slot-space head of this size replaces the run's (it starts as the copy)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if args.steps < 1 or args.batch_size < 1 or args.horizon < 1 or not (args.lr > 0 and math.isfinite(args.lr)):
        raise SystemExit(f"--steps, --batch-size and --horizon must be >= 1 and --lr a finite number > 0; got "
                         f"{args.steps}, {args.batch_size}, {args.horizon}, {args.lr}.")  # fmt: skip
    if args.max_abs_reward is not None and not (math.isfinite(args.max_abs_reward) and args.max_abs_reward > 0):
        raise SystemExit(f"--max-abs-reward must be a finite number > 0; got {args.max_abs_reward}.")
    try:  # a run folder or an exported one
        world_model, saved = load_trained(args.run)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from None
    if args.new_slot_head is not None:
        saved["world_model"], world_model = fresh_slot_head(saved["world_model"], world_model, *args.new_slot_head)
    cfg = saved["config"]
    limit = args.max_abs_reward
    if limit is None and cfg["env"]["name"] == "trifinger_push":
        limit = 0.3  # the farthest an arena position lies from the goal is ~0.26 m
    out = args.out or args.run.with_name(args.run.name + "-heads")
    if out.resolve() == args.run.resolve():
        raise SystemExit("--out must differ from RUN: the trained run is kept as it is.")
    exported = exported_files(out)
    if exported:  # an export is never a run folder, --overwrite or not
        raise SystemExit(f"--out {out} holds an exported model ({', '.join(exported)}), not a run: pick another --out.")
    created = not out.exists()
    try:  # one writer per folder: a training or another fit into --out is refused with its pid
        lock = lock_run_dir(out)  # noqa: F841 - held until the process ends
    except RuntimeError as err:
        raise SystemExit(str(err)) from None
    with undone_on_failure(out, created=created):  # a refused or failed fit leaves no trace in --out
        present = [name for name in (*RUN_ARTIFACTS, HEADS_REPORT) if (out / name).exists()]
        if present and not args.overwrite:  # checked before any work: a run is never replaced unasked
            raise SystemExit(
                f"--out {out} already holds a run ({', '.join(present)}): pick another --out, or pass --overwrite "
                "to replace it."
            )

        t0 = time.perf_counter()

        def loaded(path) -> COMPASDataset:  # another env's data is refused before any encoding
            dataset = load_dataset(path)
            if dataset.env != cfg["env"]["name"]:
                trained = cfg["env"]["name"]
                raise SystemExit(f"{path} holds {dataset.env} data, and {args.run} was trained on {trained}.")
            return dataset

        extra_train = [loaded(p) for p in args.extra_train]
        extra_eval = loaded(args.extra_eval) if args.extra_eval is not None else None

        def encoded(dataset) -> TensorDict:
            return encode_episodes(world_model, dataset, seed=args.seed, progress=True)

        def own(split: str) -> COMPASDataset:  # the run's own split, as its config names it
            path = dataset_path(cfg, split)
            dataset = load_dataset(path, env=cfg["env"]["name"], verify=split == "eval")
            try:
                check_split(cfg, split, dataset.metadata, path)
            except ValueError as err:
                raise SystemExit(str(err)) from None
            return dataset

        parts = [encoded(own("train")), *(encoded(d) for d in extra_train)]
        if len({p["action"].shape[1] for p in parts}) > 1:
            lengths = [p["action"].shape[1] + 1 for p in parts]
            raise SystemExit(f"--extra-train datasets must have the train split's episode length; got {lengths} steps.")
        train = torch.cat(parts)
        held = encoded(own("eval"))
        extra = encoded(extra_eval) if extra_eval is not None else None
        report: dict = {"run": str(args.run), "steps": args.steps, "horizon": args.horizon,
                        "batch_size": args.batch_size, "lr": args.lr, "max_abs_reward": limit,
                        "extra_train": [str(p) for p in args.extra_train],
                        "train_episodes": train.shape[0]}  # fmt: skip
        if limit is not None:

            def kept(td: TensorDict) -> TensorDict:  # episodes whose every |reward| is within the limit
                return td[(td["reward"].abs() <= limit).flatten(1).all(1)]

            train, held = kept(train), kept(held)
            extra = None if extra is None else kept(extra)
            if train.shape[0] == 0 or held.shape[0] == 0:
                raise SystemExit(
                    f"--max-abs-reward {limit} keeps {train.shape[0]} train and {held.shape[0]} eval episodes: every "
                    "episode has a larger |reward|. Raise it (the default on Push is 0.3)."
                )
        report["fitted_episodes"] = train.shape[0]
        horizons = [h for h in (1, 3, 5) if h + 1 <= held["action"].shape[1]]

        def measure(episodes: TensorDict) -> dict:
            out = head_errors(world_model, episode_transitions(episodes))
            if world_model.slot_dynamics is not None:
                out["rollouts"] = rollout_errors(world_model, episodes, horizons)
            return out

        report["before"] = measure(held)
        if extra is not None:
            report["extra_eval"], report["extra_eval_before"] = str(args.extra_eval), measure(extra)
        fit = dict(steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, progress=True)
        if args.horizon > 1 and world_model.slot_dynamics is None:
            raise SystemExit(f"--horizon {args.horizon} rolls out the slot-space head, which {args.run} has not "
                             "(model.dynamics=slots); use --horizon 1.")  # fmt: skip
        try:
            if args.horizon == 1:
                report["last_losses"] = fit_heads(world_model, episode_transitions(train), **fit)
            else:
                report["last_losses"] = fit_heads_rollout(world_model, train, horizon=args.horizon, **fit)
        except FloatingPointError as err:  # a diverged fit stops here, as training does: nothing is written
            raise SystemExit(str(err)) from None
        report["after"] = measure(held)
        if extra is not None:
            report["extra_eval_after"] = measure(extra)
        report["wall_s"] = time.perf_counter() - t0

        try:  # before anything of an earlier run in --out is deleted
            check_refit_finite(world_model, out)
        except ValueError as err:
            raise SystemExit(str(err)) from None
        if present:  # --overwrite: nothing of the old run stays beside the new one
            claim_run_dir(out, resume=False, overwrite=True)
            (out / HEADS_REPORT).unlink(missing_ok=True)
        save_refitted_run(args.run, out, world_model, saved=saved, command=" ".join(["python", *sys.argv]))
        write_text(out / HEADS_REPORT, json.dumps(report, indent=2))
        for when in [w for w in ("before", "after", "extra_eval_before", "extra_eval_after") if w in report]:
            e = report[when]
            line = f"{when}: reward R^2 {e['reward_r2']:.3f} (RMSE {e['reward_rmse']:.4f})"
            if "dynamics_vs_copy" in e:
                line += f", slot-space MSE {e['dynamics_mse']:.4f} = {e['dynamics_vs_copy']:.2f} x copying the slots"
            for h, r in e.get("rollouts", {}).items():
                line += (f"; {h} steps: slots {r['slots_vs_copy']:.2f} x copying, reward R^2 {r['reward_r2']:.3f}, "
                         f"its change {r['reward_change_r2']:.3f}")  # fmt: skip
            split = (f"{args.extra_eval}, {extra.shape[0]}" if when.startswith("extra")
                     else f"eval split, {held.shape[0]}")  # fmt: skip
            print(line + f" ({split} episodes)")
        print(f"wrote {out} (checkpoint.pt, heads.json) in {report['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
