"""Closed-loop Push episodes with a run's planners, kept with their true states: the data of one
round of the model-based loop (collect with the planner, refit the heads, plan again).

    python experiments/push_loop/collect_planner.py RUN EPISODES SEED OUT.pt [--threads 2] \\
        [--local-std STD] [--space all|xyz]

Episode e starts from ``set_seed(SEED + e)`` and runs 30 steps of 4 control periods. Without
``--local-std`` even episodes plan with TorchRL's CEM and odd ones with MPPI (every step from mean
0, std 1); with it, every episode plans with MPPI warm-started at the shifted plan with that std.
``--space xyz``: the planners search fingertip 0's target only (``plan.py push --one-finger``). The
planners come from ``torchrl_compas.planning.make_planner``.

Outputs: OUT.pt holds a tensordict ``[E, 31]``: ``pixels``, ``action`` (the last one zero),
``object_poses``, ``fingertip_positions`` and ``reward`` (minus the cube-to-goal distance of each
frame); one line per episode on stdout (``results/trifinger-push-dynamics/loop/collect-round*.log``
and ``one-finger/collect-round*.log``). The .pt files are inputs of ``fit_loop.py``, not kept.
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.envs.trifinger import DEFAULT_GOAL
from torchrl_compas.envs.trifinger_expert import one_fingertip_subspace
from torchrl_compas.planning import make_planner, planning_policy
from torchrl_compas.training.runs import load_run

KEYS = ("pixels", "object_poses", "fingertip_positions")
SETTINGS = {"horizon": 3, "optim_steps": 3, "candidates": 64}


@torch.no_grad()
def collect(run: str, episodes: int, seed: int, out: str, local: float = 0.0, space: str = "all") -> None:
    """Plan ``episodes`` episodes on the real env and save them to ``out`` (see the module docstring)."""
    if space not in ("all", "xyz"):
        raise ValueError(f"space must be 'all' or 'xyz'; got {space!r}.")
    wm, dataset, _ = load_run(run, "cpu", None)
    encoder = COMPASEnv(wm.with_dynamics("slots"), dataset.data["pixels"][:256], seed=0)
    real = make_env("trifinger_push", 32, max_episode_steps=30, action_repeat=4)
    full = lambda a: a  # noqa: E731
    imagined = encoder
    if space == "xyz":
        sub = one_fingertip_subspace()
        imagined, real, full = TransformedEnv(encoder, sub), TransformedEnv(real, sub.clone()), sub.full_action
    gen = torch.Generator().manual_seed(seed)
    spec = real.action_spec
    if local:
        mppi = make_planner("mppi", imagined, **SETTINGS, generator=gen, init_std=local, warm_start=True)
        policies = [planning_policy(encoder, mppi, action_spec=spec)]
    else:
        cem = make_planner("cem", imagined, **SETTINGS, top_k=8)
        mppi = make_planner("mppi", imagined, **SETTINGS, generator=gen)
        policies = [planning_policy(encoder, p, action_spec=spec) for p in (cem, mppi)]
    torch.manual_seed(seed)
    kept, t0 = [], time.perf_counter()
    for e in range(episodes):
        policy = policies[e % len(policies)]
        real.set_seed(seed + e)
        td = real.reset()
        rows = []
        for _ in range(30):
            td = policy(td)
            row = td.select(*KEYS).clone()
            row["action"] = full(td["action"])  # the 9-d action the real env received
            rows.append(row)
            td = real.step(td)
            last = td["next"].select(*KEYS).clone()
            td = step_mdp(td, keep_other=False)
        last["action"] = torch.zeros(9)
        ep = torch.stack(rows + [last])  # [31]
        cube = ep["object_poses"][:, 0, :2].double()
        ep["reward"] = (-(cube - torch.tensor(DEFAULT_GOAL, dtype=torch.float64)).norm(dim=-1)).float()[:, None]
        kept.append(ep)
        print(f"{e} final {float(-ep['reward'][-1]):.3f} start {float(-ep['reward'][0]):.3f} "
              f"{time.perf_counter() - t0:.0f}s", flush=True)  # fmt: skip
    torch.save(torch.stack(kept), out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="a Push run folder with refitted heads")
    parser.add_argument("episodes", type=int, help="episodes to collect")
    parser.add_argument("seed", type=int, help="episode e starts from set_seed(SEED + e); seeds the planners")
    parser.add_argument("out", type=str, help="the .pt file to write")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--local-std", type=float, default=0.0,
                        help="> 0: MPPI warm-started at the shifted plan with this std (every episode)")  # fmt: skip
    parser.add_argument("--space", choices=("all", "xyz"), default="all",
                        help="xyz: the planners search fingertip 0's target only")  # fmt: skip
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    collect(args.run, args.episodes, args.seed, args.out, args.local_std, args.space)


if __name__ == "__main__":
    main()
