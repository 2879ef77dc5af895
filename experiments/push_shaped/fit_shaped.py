"""How well can a Push run's heads learn a dense planning reward? Refit its reward and slot-space
heads on 3-step rollouts (``fit_heads_rollout``) with a dense, CausalWorld-like planning reward.

The reward: minus the cube-to-goal distance minus W times the nearest fingertip's distance to the
cube centre, recomputed from the datasets' true states (the task's metric stays the cube-to-goal
distance). Train: the run's train split plus NOISY_TRAIN; measured on the run's eval split and
NOISY_EVAL, before and after.

    python experiments/push_shaped/fit_shaped.py RUN NOISY_TRAIN NOISY_EVAL W STEPS OUT [--behind]
    # here: RUN = the rollout5 heads, W 0.33, 3000 steps (4.7 min fitting, 2 threads)
    # --behind: the fingertip's distance to the point behind the cube (on the line from the goal,
    # at pushing height, where PushExpert descends) instead of to its centre; RUN = the first's
    # output (8 min fitting, 1 thread)

Outputs: OUT, a run folder with the refitted heads and its ``heads.json`` (the report), kept as
``results/trifinger-push-dynamics/shaped/heads-*.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch

from torchrl_compas.data import load_dataset
from torchrl_compas.envs.trifinger import DEFAULT_GOAL
from torchrl_compas.envs.trifinger_expert import dense_push_reward
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.heads import encode_episodes, fit_heads_rollout, rollout_errors
from torchrl_compas.training.runs import load_run, save_refitted_run


def encoded_shaped(world_model, path, weight: float, behind: bool = False):
    """The episodes of ``path`` encoded, whole episodes above 0.3 m dropped, the reward replaced
    (``behind``: the fingertip's distance to the point behind the cube instead of its centre)."""
    ep = encode_episodes(world_model, load_dataset(path), seed=0)
    states = load_dataset(path).episodes()
    ep = ep[(ep["reward"].abs() <= 0.3).flatten(1).all(1)]
    states = states[(states["next", "reward"][:, :-1].abs() <= 0.3).flatten(1).all(1)]
    cube, fingers = states["object_poses"][:, 1:, 0, :3], states["fingertip_positions"][:, 1:]  # frame t + 1
    goal = -(cube[..., :2] - torch.tensor(DEFAULT_GOAL)).norm(dim=-1)
    if not torch.allclose(goal, ep["reward"][..., 0], atol=1e-4):
        raise RuntimeError(f"{path}: the recomputed cube-to-goal reward differs from the stored one.")
    ep = ep.clone()
    ep["reward"] = dense_push_reward(cube, fingers, weight, behind)[..., None]
    return ep


def refit_shaped(
    run: str, noisy_train: str, noisy_eval: str, weight: float, steps: int, out: str, behind: bool = False
) -> dict:
    """Refit the heads, write OUT and its ``heads.json``, and return the report."""
    world_model, _, cfg = load_run(run, "cpu", None)
    paths = (dataset_path(cfg, "train"), noisy_train)
    train = torch.cat([encoded_shaped(world_model, p, weight, behind) for p in paths])
    held = {"expert-mix eval": encoded_shaped(world_model, dataset_path(cfg, "eval"), weight, behind),
            "noisy-expert eval": encoded_shaped(world_model, noisy_eval, weight, behind)}  # fmt: skip
    report = {"run": run, "weight": weight, "behind": behind, "steps": steps, "train_episodes": train.shape[0]}
    report["before"] = {k: rollout_errors(world_model, v, (1, 3)) for k, v in held.items()}
    t0 = time.perf_counter()
    report["last_losses"] = fit_heads_rollout(world_model, train, horizon=3, steps=steps, seed=0)
    report["fit_wall_s"] = time.perf_counter() - t0
    report["after"] = {k: rollout_errors(world_model, v, (1, 3)) for k, v in held.items()}
    save_refitted_run(run, out, world_model)
    (Path(out) / "heads.json").write_text(json.dumps(report, indent=1))
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="the Push run folder whose heads are refitted")
    parser.add_argument("noisy_train", type=str, help="the noisy-expert train split (collect_noisy.py)")
    parser.add_argument("noisy_eval", type=str, help="the noisy-expert eval split")
    parser.add_argument("weight", type=float, help="W, the fingertip term's weight")
    parser.add_argument("steps", type=int, help="fitting steps")
    parser.add_argument("out", type=str, help="the run folder to write")
    parser.add_argument("--behind", action="store_true", help="the fingertip term to the point behind the cube")
    parser.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 2)),
                        help="torch threads (default: OMP_NUM_THREADS, else 2)")  # fmt: skip
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    refit_shaped(args.run, args.noisy_train, args.noisy_eval, args.weight, args.steps, args.out, args.behind)


if __name__ == "__main__":
    main()
