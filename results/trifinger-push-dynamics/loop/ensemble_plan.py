"""Plan Push with an ensemble of M refitted heads (``fit_loop.py ... MEMBERS``), pessimistic against
the planner exploiting model errors: an imagined step's reward is the members' mean minus LAM
times their std, each member stepping its own copy of the slots (stacked along the slot axis).

    python results/trifinger-push-dynamics/loop/ensemble_plan.py RUN ENSEMBLE.pt LAM EPISODES [LOCAL_STD]

``control()``'s seeded episodes (seed 0, the initial states of ``recipes/plan.py``), 30 steps of 4
control periods; CEM and MPPI with plan.py's settings, warm-started with ``LOCAL_STD`` when given.
"""

from __future__ import annotations

import copy
import sys

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.world_model import COMPASWorldModel
from torchrl_compas.planning import CEMPlanner, ReturnCEMPlanner, ReturnMPPIPlanner, control, planning_policy
from torchrl_compas.planning.stats import mean_ci
from torchrl_compas.training.runs import load_run


class EnsembleDynamics(nn.Module):
    """``slots [B, M*K, D]`` (member-major), ``action [B, A]`` -> each member's next slots."""

    def __init__(self, members: list[nn.Module], k: int) -> None:
        super().__init__()
        self.members, self.k, self.action_dim = nn.ModuleList(members), k, members[0].action_dim

    def forward(self, slots: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        parts = slots.unflatten(1, (len(self.members), self.k))
        return torch.cat([m(parts[:, i], action) for i, m in enumerate(self.members)], 1)


class PessimisticReward(nn.Module):
    """``slots [*, M*K, D]`` -> mean minus ``lam`` std of the members' rewards, ``[*, 1]``."""

    def __init__(self, members: list[nn.Module], k: int, lam: float) -> None:
        super().__init__()
        self.members, self.k, self.lam = nn.ModuleList(members), k, float(lam)

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        parts = slots.reshape(-1, len(self.members), self.k, slots.shape[-1])
        r = torch.cat([m(parts[:, i]) for i, m in enumerate(self.members)], -1)  # [B, M]
        return (r.mean(-1, keepdim=True) - self.lam * r.std(-1, keepdim=True)).reshape(*slots.shape[:-2], 1)


def ensemble_model(wm, states: list[dict], lam: float) -> COMPASWorldModel:
    k, dynamics, rewards = wm.config.slots.num_slots, [], []
    for st in states:
        d = copy.deepcopy(wm.slot_dynamics.dynamics)
        d.load_state_dict({n.removeprefix("dynamics."): v for n, v in st["slot_dynamics"].items()})
        r = copy.deepcopy(wm.reward_model.module)
        r.load_state_dict(st["reward"])
        dynamics.append(d.eval())
        rewards.append(r.eval())
    reward = TensorDictModule(PessimisticReward(rewards, k, lam), in_keys=[("next", "slots")],
                              out_keys=[("next", "reward")])  # fmt: skip
    ens = COMPASWorldModel(wm.tokenizer, wm.slot_encoder, SlotSpaceTransition(EnsembleDynamics(dynamics, k)), reward,
                           token_transition=wm.token_transition, slot_dynamics=None, config=wm.config, keys=wm.keys,
                           action_size=wm.action_size, discrete=False).eval()  # fmt: skip
    encode = ens.encode_pixels

    def encode_pixels(pixels, generator=None):  # every member starts from the same encoded slots
        tokens, slots = encode(pixels, generator)
        return tokens, slots.tile(*([1] * (slots.ndim - 2)), len(states), 1)

    ens.encode_pixels = encode_pixels
    return ens


def main(run: str, ensemble: str, lam: float, episodes: int, local: float = 0.0) -> None:
    wm, dataset, _ = load_run(run, "cpu", None)
    imagined = COMPASEnv(ensemble_model(wm, torch.load(ensemble, weights_only=False), lam),
                         dataset.data["pixels"][:256], seed=0)  # fmt: skip

    def make_real():
        return make_env("trifinger_push", 32, max_episode_steps=30, action_repeat=4)

    spec = make_real().action_spec
    for name in ("cem", "mppi"):
        gen = torch.Generator().manual_seed(0)
        if name == "cem":
            planner = (ReturnCEMPlanner(imagined, 3, 3, 64, top_k=8, generator=gen, init_std=local, warm_start=True)
                       if local else CEMPlanner(imagined, 3, 3, 64, 8))  # fmt: skip
        else:
            std = local or 1.0
            planner = ReturnMPPIPlanner(imagined, 3, 3, 64, generator=gen, init_std=std, warm_start=bool(local))
        policy = planning_policy(imagined, planner, action_spec=spec)
        r = control(make_real, policy, episodes=episodes, steps=30, seed=0)
        m, lo, hi = mean_ci([-f for f in r["final_rewards"]])
        print(f"{name}, lam {lam:g}, local std {local:g}: final cube-to-goal distance {m:.3f} [{lo:.3f}, {hi:.3f}] m, "
              f"{r['wall_s']:.0f} s", flush=True)  # fmt: skip


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    a = sys.argv[1:]
    main(a[0], a[1], float(a[2]), int(a[3]), float(a[4]) if len(a) > 4 else 0.0)
