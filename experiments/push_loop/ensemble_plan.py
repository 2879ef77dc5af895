"""Plan Push with an ensemble of M refitted heads (``fit_loop.py ... MEMBERS``), pessimistic against
the planner exploiting model errors: does it end closer to the goal than one set of heads?

An imagined step's reward is the members' mean minus LAM times their std, each member stepping
its own copy of the slots (stacked along the slot axis).

    python experiments/push_loop/ensemble_plan.py RUN ENSEMBLE.pt LAM EPISODES [--local-std STD]

``control()``'s seeded episodes (seed 0, the initial states of ``recipes/plan.py``), 30 steps of 4
control periods; CEM and MPPI with plan.py's settings (``torchrl_compas.planning.make_planner``),
warm-started with ``--local-std`` when given.

Outputs (one line per planner on stdout): ``results/trifinger-push-dynamics/loop/ensemble.txt``.
"""

from __future__ import annotations

import argparse
import copy

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.world_model import COMPASWorldModel
from torchrl_compas.planning import control, make_planner, planning_policy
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
    """``wm`` with the slot-space dynamics and the reward head of each member of ``states``
    (``fit_loop.py``'s list of state dicts): slots ``[*, M*K, D]``, reward ``[*, 1]``."""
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


@torch.no_grad()
def plan_with_ensemble(run: str, ensemble: str, lam: float, episodes: int, local: float = 0.0) -> None:
    """Print CEM's and MPPI's final cube-to-goal distance with the ensemble (see the module docstring)."""
    wm, dataset, _ = load_run(run, "cpu", None)
    imagined = COMPASEnv(ensemble_model(wm, torch.load(ensemble, weights_only=False), lam),
                         dataset.data["pixels"][:256], seed=0)  # fmt: skip

    def make_real():
        return make_env("trifinger_push", 32, max_episode_steps=30, action_repeat=4)

    spec = make_real().action_spec
    for name in ("cem", "mppi"):
        gen = torch.Generator().manual_seed(0)
        planner = make_planner(name, imagined, horizon=3, optim_steps=3, candidates=64, top_k=8, generator=gen,
                               init_std=local or 1.0, warm_start=bool(local))  # fmt: skip
        policy = planning_policy(imagined, planner, action_spec=spec)
        r = control(make_real, policy, episodes=episodes, steps=30, seed=0)
        m, lo, hi = mean_ci([-f for f in r["final_rewards"]])
        print(f"{name}, lam {lam:g}, local std {local:g}: final cube-to-goal distance {m:.3f} [{lo:.3f}, {hi:.3f}] m, "
              f"{r['wall_s']:.0f} s", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=str, help="the Push run folder the ensemble was refitted from")
    parser.add_argument("ensemble", type=str, help="fit_loop.py's OUT.pt with MEMBERS > 0")
    parser.add_argument("lam", type=float, help="LAM: the imagined reward is the members' mean minus LAM std")
    parser.add_argument("episodes", type=int, help="control() episodes per planner (seed 0)")
    parser.add_argument("--local-std", type=float, default=0.0,
                        help="> 0: both planners warm-started at the shifted plan with this std")  # fmt: skip
    args = parser.parse_args(argv)
    plan_with_ensemble(args.run, args.ensemble, args.lam, args.episodes, args.local_std)


if __name__ == "__main__":
    main()
