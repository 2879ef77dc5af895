"""Closed-loop Push control with a perfect model: what the planner, its horizon and Push's reward
allow, apart from what the learned dynamics allow.

CEM with the planner settings of ``recipes/plan.py`` (horizon H, C candidates, 3 refinements,
top-8) imagines in the true MuJoCo simulator (:class:`SimulatorEnv`: each candidate steps its own
copy of the real env's state, ``TriFingerEnv.get_state`` / ``set_state`` / ``simulate``) and
scores candidates by the true reward.

    python experiments/push_dynamics/perfect_model_cem.py [--horizon 3] [--candidates 64] [--episodes 20] \\
        [--local-std STD] [--space all|xyz|xy] > OUT.json

``--local-std`` 0 (default): every step starts from mean 0, std 1: TorchRL's ``CEMPlanner``
(``torchrl_compas.planning.make_planner("cem", ...)``) on :class:`SimulatorEnv`. Otherwise each
step starts from the previous refined plan shifted by one step, with that std (local moves; the
episode's first step from mean 0, std 1), and the elites' std is the sample std (``n - 1``)
without a floor, as TorchRL's CEM computes it: ``ReturnCEMPlanner`` computes the population std
with a floor and starts each episode at ``init_std``, so this loop is kept here to reproduce
``perfect-model/cem-local0.2.json``. ``--space xyz`` / ``xy``: candidates move fingertip 0 only,
the others parked (``plan.py push --one-finger``'s subspace, ``one_fingertip_subspace``; ``xy`` at
pushing height). Episode e starts from ``reset(seed=e)``: not ``control()``'s initial states, so
the comparison is paired against each episode's own start distance (parked fingertips end there).

Outputs (JSON on stdout): ``results/trifinger-push-dynamics/perfect-model/*.json``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_compas.envs.trifinger import STATE_KEYS, TriFingerEnv
from torchrl_compas.envs.trifinger_expert import LOW, one_fingertip_subspace
from torchrl_compas.planning import ActionSequence, make_planner
from torchrl_compas.planning.stats import mean_ci

TOP_K, OPTIM_STEPS = 8, 3


class SimulatorEnv(EnvBase):
    """TriFinger itself as a model-based env: the observation is the simulator's state (the arrays
    of ``TriFingerEnv.get_state``, float64), and each row of a batch ``[*]`` steps its own state
    by its ``action [*, 9]`` (``set_state``, ``simulate``, ``get_state`` on ``sim``); the reward
    ``[*, 1]`` is the true one, in float32 as imagined rewards are (in float64 the candidates that
    leave the cube alone differ by 1e-17 and no longer tie). Batch-unlocked, as model-based envs
    are: a planner expands one start state to its candidates.

    Args:
        sim: the TriFinger env that simulates (its own state is overwritten at every step).
    """

    @classmethod
    def __new__(cls, *args, **kwargs):
        return super().__new__(cls, *args, _batch_locked=False, **kwargs)

    def __init__(self, sim: TriFingerEnv) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.sim = sim
        state = sim.get_state()
        self.observation_spec = Composite({k: Unbounded(shape=v.shape, dtype=torch.float64) for k, v in state.items()})
        self.action_spec = Bounded(-1.0, 1.0, shape=(9,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool), terminated=Categorical(2, shape=(1,), dtype=torch.bool)
        )

    def state_of(self, env: TriFingerEnv) -> TensorDict:
        """``env``'s current state as this env's observation (batch ``[]``)."""
        return TensorDict({k: torch.from_numpy(v) for k, v in env.get_state().items()}, [])

    def _done(self, batch: torch.Size) -> dict:
        false = torch.zeros(*batch, 1, dtype=torch.bool)
        return {"done": false, "terminated": false.clone()}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "qpos" in tensordict.keys():
            return TensorDict({**tensordict.select(*STATE_KEYS), **self._done(tensordict.batch_size)},
                              tensordict.batch_size)  # fmt: skip
        return self.state_of(self.sim).update(self._done(torch.Size([])))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        flat = tensordict.reshape(-1)
        states = {k: flat.get(k).numpy() for k in STATE_KEYS}
        actions = flat.get(self.action_key).numpy()
        rewards, after = [], []
        for i in range(flat.shape[0]):
            self.sim.set_state({k: v[i] for k, v in states.items()})
            rewards.append(self.sim.simulate(actions[i]))
            after.append(self.sim.get_state())
        out = {k: torch.from_numpy(np.stack([s[k] for s in after])) for k in STATE_KEYS}
        out["reward"] = torch.tensor(rewards, dtype=torch.float32)[:, None]
        return TensorDict(out, flat.batch_size).reshape(batch).update(self._done(batch))

    def _set_seed(self, seed: int | None) -> None:
        pass  # deterministic


def warm_started_cem(imagined: EnvBase, start: TensorDict, mean: torch.Tensor, std: torch.Tensor, c: int,
                     gen: torch.Generator) -> torch.Tensor:  # fmt: skip
    """``OPTIM_STEPS`` CEM refinements from ``mean [H, F]``, ``std [H, F]``, candidates scored by
    ``imagined``'s return from ``start``; the refined mean ``[H, F]`` (elites' std: the sample std)."""
    h, dim = mean.shape
    for _ in range(OPTIM_STEPS):
        actions = (mean + std * torch.randn(c, h, dim, generator=gen)).clamp(-1, 1)
        rollout = imagined.rollout(h, policy=ActionSequence(actions), auto_reset=False,
                                   tensordict=start.expand(c).clone(), break_when_any_done=False)  # fmt: skip
        returns = rollout["next", "reward"].sum(1).reshape(-1).float()
        top = actions[returns.topk(TOP_K).indices]
        mean, std = top.mean(0), top.std(0)
    return mean


@torch.no_grad()
def perfect_model_control(h: int = 3, c: int = 64, episodes: int = 20, local: float = 0.0, space: str = "all",
                          steps: int = 30) -> dict:  # fmt: skip
    """The report: each episode's start and final cube-to-goal distance, their means and
    intervals (see the module docstring)."""
    if space not in ("all", "xyz", "xy"):
        raise ValueError(f"space must be 'all', 'xyz' or 'xy'; got {space!r}.")
    full, dim, sub = (lambda u: u), 9, None  # noqa: E731
    if space != "all":
        sub = one_fingertip_subspace(height=LOW if space == "xy" else None)
        full, dim = sub.full_action, sub.free.numel()
    env = TriFingerEnv("push", image_size=32, labels=False, action_repeat=4)
    sim = SimulatorEnv(TriFingerEnv("push", image_size=32, labels=False, action_repeat=4))
    imagined = sim if sub is None else TransformedEnv(sim, sub)
    torch.manual_seed(0)  # TorchRL's CEMPlanner draws from the global generator
    gen = torch.Generator().manual_seed(0)
    planner = make_planner("cem", imagined, horizon=h, optim_steps=OPTIM_STEPS, candidates=c, top_k=TOP_K)
    rows, t0 = [], time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=ep)
        start = -env.reward()
        mean = torch.zeros(h, dim)
        for t in range(steps):
            state = sim.state_of(env)
            if not local:
                action = planner(state)["action"]
            else:
                if t > 0:
                    mean, std = torch.cat([mean[1:], mean[-1:]]), torch.full((h, dim), local)
                else:
                    mean, std = torch.zeros(h, dim), torch.ones(h, dim)
                mean = warm_started_cem(imagined, state, mean, std, c, gen)
                action = mean[0]
            env.step(full(action).numpy())
        rows.append({"episode": ep, "start_distance": start, "final_distance": -env.reward()})
    wall = time.perf_counter() - t0
    final = mean_ci([r["final_distance"] for r in rows])
    paired = mean_ci([r["final_distance"] - r["start_distance"] for r in rows])
    return {"horizon": h, "candidates": c, "episodes": episodes, "steps": steps, "action_repeat": 4,
            "local_std": local, "space": space, "final_distance_ci": final, "final_minus_start_ci": paired,
            "start_distance_mean": float(np.mean([r["start_distance"] for r in rows])), "wall_s": wall,
            "actions_per_s": episodes * steps / wall, "per_episode": rows}  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--horizon", type=int, default=3, help="H, imagined steps per candidate")
    parser.add_argument("--candidates", type=int, default=64, help="C, candidates per refinement")
    parser.add_argument("--episodes", type=int, default=20, help="episodes, episode e from reset(seed=e)")
    parser.add_argument("--local-std", type=float, default=0.0,
                        help="0: each step from mean 0, std 1; > 0: from the shifted plan with this std")  # fmt: skip
    parser.add_argument("--space", choices=("all", "xyz", "xy"), default="all",
                        help="xyz / xy: fingertip 0 only, the others parked (xy: at pushing height)")  # fmt: skip
    parser.add_argument("--steps", type=int, default=30, help="steps per episode (4 control periods each)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    report = perfect_model_control(args.horizon, args.candidates, args.episodes, args.local_std, args.space,
                                   args.steps)  # fmt: skip
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
