"""Closed-loop Push episodes with a run's planners, kept with their true states: the data of one
round of the model-based loop (collect with the planner, refit the heads, plan again).

    python results/trifinger-push-dynamics/loop/collect_planner.py RUN EPISODES SEED OUT.pt [THREADS] [LOCAL_STD] [xyz]

Episode e starts from ``set_seed(SEED + e)`` and runs 30 steps of 4 control periods. Without
``LOCAL_STD`` even episodes plan with TorchRL's CEM and odd ones with MPPI (every step from mean 0,
std 1); with it, every episode plans with MPPI warm-started at the shifted plan with that std.
``xyz``: the planners search fingertip 0's target only (``plan.py --one-finger``).
OUT.pt holds a tensordict ``[E, 31]``: ``pixels``, ``action`` (the last one zero), ``object_poses``,
``fingertip_positions`` and ``reward`` (minus the cube-to-goal distance of each frame).
"""

from __future__ import annotations

import sys
import time

import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.envs.trifinger import DEFAULT_GOAL
from torchrl_compas.planning import CEMPlanner, ReturnMPPIPlanner, planning_policy
from torchrl_compas.planning.scripted import one_fingertip_subspace
from torchrl_compas.training.runs import load_run

KEYS = ("pixels", "object_poses", "fingertip_positions")


def main(run: str, episodes: int, seed: int, out: str, local: float = 0.0, space: str = "all") -> None:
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
        mppi = ReturnMPPIPlanner(imagined, 3, 3, 64, generator=gen, init_std=local, warm_start=True)
        policies = [planning_policy(encoder, mppi, action_spec=spec)]
    else:
        cem, mppi = CEMPlanner(imagined, 3, 3, 64, 8), ReturnMPPIPlanner(imagined, 3, 3, 64, generator=gen)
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


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    a = sys.argv[1:]
    torch.set_num_threads(int(a[4]) if len(a) > 4 else 2)
    main(a[0], int(a[1]), int(a[2]), a[3], float(a[5]) if len(a) > 5 else 0.0, *a[6:7])
