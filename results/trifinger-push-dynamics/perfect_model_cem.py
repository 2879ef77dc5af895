"""Closed-loop Push control with a perfect model: CEM with the planner settings of ``recipes/plan.py``
(horizon H, C candidates, 3 refinements, top-8) imagining in a copy of the true MuJoCo simulator and
scoring candidates by the true reward. It separates what the planner, its horizon and Push's
reward allow from what the learned dynamics allow.

    python results/trifinger-push-dynamics/perfect_model_cem.py [H] [C] [EPISODES] [LOCAL_STD] [xyz|xy] > OUT.json

``LOCAL_STD`` 0 (default): every step starts from mean 0, std 1 (TorchRL's CEMPlanner). Otherwise
each step starts from the previous refined plan shifted by one step, with that std (local moves).
``xyz`` / ``xy``: candidates move fingertip 0 only, the others parked (``plan.py --one-finger``'s
subspace, :func:`~torchrl_compas.planning.scripted.one_fingertip_subspace`; ``xy`` at pushing height).
Episode e starts from ``reset(seed=e)``: not ``control()``'s initial states, so the comparison is
paired against each episode's own start distance (parked fingertips end there).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import torch

from torchrl_compas.envs.trifinger import SUBSTEPS, TriFingerEnv
from torchrl_compas.planning.scripted import LOW, one_fingertip_subspace
from torchrl_compas.planning.stats import mean_ci


def main(h: int = 3, c: int = 64, episodes: int = 20, local: float = 0.0, space: str = "all", steps: int = 30) -> dict:
    if space not in ("all", "xyz", "xy"):
        raise ValueError(f"space must be 'all', 'xyz' or 'xy'; got {space!r}.")
    full, dim = (lambda u: u), 9  # noqa: E731
    if space != "all":
        sub = one_fingertip_subspace(height=LOW if space == "xy" else None)
        full, dim = sub.full_action, sub.free.numel()
    env = TriFingerEnv("push", image_size=32, labels=False, action_repeat=4)
    sim = TriFingerEnv("push", image_size=32, labels=False, action_repeat=4)
    mj = env._mujoco

    def true_return(state, actions: np.ndarray) -> float:
        sim.data.qpos[:], sim.data.qvel[:], sim.data.ctrl[:] = state
        mj.mj_forward(sim.model, sim.data)
        total = 0.0
        for a in actions:
            sim.data.ctrl[:] = sim._targets_from_action(full(torch.from_numpy(a)).numpy())
            mj.mj_step(sim.model, sim.data, nstep=SUBSTEPS * sim.action_repeat)
            total += sim._reward()
        return total

    gen = torch.Generator().manual_seed(0)
    rows, t0 = [], time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=ep)
        start = -env._reward()
        mean = torch.zeros(h, dim)
        for t in range(steps):
            state = (env.data.qpos.copy(), env.data.qvel.copy(), env.data.ctrl.copy())
            if local and t > 0:
                mean, std = torch.cat([mean[1:], mean[-1:]]), torch.full((h, dim), local)
            else:
                mean, std = torch.zeros(h, dim), torch.ones(h, dim)
            for _ in range(3):
                actions = (mean + std * torch.randn(c, h, dim, generator=gen)).clamp(-1, 1)
                returns = torch.tensor([true_return(state, a.numpy()) for a in actions])
                top = actions[returns.topk(8).indices]
                mean, std = top.mean(0), top.std(0)
            env.step(full(mean[0]).numpy())
        rows.append({"episode": ep, "start_distance": start, "final_distance": -env._reward()})
    wall = time.perf_counter() - t0
    final = mean_ci([r["final_distance"] for r in rows])
    paired = mean_ci([r["final_distance"] - r["start_distance"] for r in rows])
    return {"horizon": h, "candidates": c, "episodes": episodes, "steps": steps, "action_repeat": 4,
            "local_std": local, "space": space, "final_distance_ci": final, "final_minus_start_ci": paired,
            "start_distance_mean": float(np.mean([r["start_distance"] for r in rows])), "wall_s": wall,
            "actions_per_s": episodes * steps / wall, "per_episode": rows}  # fmt: skip


if __name__ == "__main__":
    torch.set_num_threads(1)
    a = sys.argv[1:]
    print(json.dumps(main(*(int(x) for x in a[:3]), *(float(x) for x in a[3:4]), *a[4:5]), indent=1))
