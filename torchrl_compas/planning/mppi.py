"""Model-predictive path integral control (and the cross-entropy method) over a model-based env,
from imagined rewards alone.

Named apart from TorchRL's ``torchrl.modules.planners.MPPIPlanner``, which weighs candidates by
what an ``advantage_module`` writes at ``"advantage"`` (a reward-to-go module would do, not
necessarily a value network), with ``exp(temperature * advantage)`` over its top-k, no
standardisation, no floor on the refined std, the global generator, and a hard-coded
``"action"`` key. :class:`ReturnMPPIPlanner` weighs candidates by their imagined return with a
scale-free softmax over standardised returns, floors the std, takes a seeded generator and
respects ``action_key``; :class:`ReturnCEMPlanner` is the same loop with CEM's elite update, and,
unlike TorchRL's ``CEMPlanner``, an initial std and a warm start.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase
from torchrl.modules.planners import MPCPlannerBase


class ActionSequence:
    """A rollout policy that writes ``actions[..., j, :]`` at its j-th call (``actions [*, H, A]``)."""

    def __init__(self, actions: torch.Tensor, action_key: NestedKey = "action") -> None:
        self.actions = actions
        self.action_key = action_key
        self.step = 0

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.step >= self.actions.shape[-2]:
            raise ValueError(f"ActionSequence holds {self.actions.shape[-2]} steps; the rollout asked for more.")
        tensordict.set(self.action_key, self.actions[..., self.step, :])
        self.step += 1
        return tensordict


class ReturnMPPIPlanner(MPCPlannerBase):
    """MPPI on imagined returns: sample ``num_candidates`` action sequences around a Gaussian, imagine them for
    ``planning_horizon`` steps, and move the Gaussian to the average of the candidates weighted
    by ``softmax(z / temperature)``, ``z`` the candidates' returns standardised over the
    candidates (scale-free: returns of any unit work with the default temperature). Repeats
    ``optim_steps`` times and returns the first action of the mean.

    Args:
        env: the model-based env to imagine in (e.g. :class:`~torchrl_compas.envs.COMPASEnv`).
        planning_horizon: ``H``.
        optim_steps: refinement iterations.
        num_candidates: sequences per iteration.
        temperature: softmax temperature on the standardised returns.
        init_std: initial standard deviation of the Gaussian.
        min_std: floor of the refined standard deviation.
        warm_start: start each call's Gaussian at the previous call's refined sequence shifted by
            one step (its last action repeated), as MPC does, instead of at 0; rows whose
            ``is_init`` is True (an episode's first step; our envs write it) start at 0 again.
            Candidates then explore around the plan being carried out, not the whole action box.
        generator: seeds the candidate noise (default: the global generator).
        reward_key: the imagined reward the candidates are ranked by.
        action_key: the action the planner writes.
    """

    def __init__(
        self,
        env: EnvBase,
        planning_horizon: int,
        optim_steps: int,
        num_candidates: int,
        *,
        temperature: float = 0.5,
        init_std: float = 1.0,
        min_std: float = 0.05,
        warm_start: bool = False,
        generator: torch.Generator | None = None,
        reward_key: NestedKey = ("next", "reward"),
        action_key: NestedKey = "action",
    ) -> None:
        super().__init__(env=env, action_key=action_key)
        for name, value in (
            ("planning_horizon", planning_horizon),
            ("optim_steps", optim_steps),
            ("num_candidates", num_candidates),
        ):
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1; got {value}.")
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0; got {temperature}.")
        self.planning_horizon = int(planning_horizon)
        self.optim_steps = int(optim_steps)
        self.num_candidates = int(num_candidates)
        self.temperature = float(temperature)
        self.init_std = float(init_std)
        self.min_std = float(min_std)
        self.warm_start = bool(warm_start)
        self.generator = generator
        self.reward_key = reward_key
        self.planning_action_key = action_key
        self.last_plan: dict[str, torch.Tensor] = {}
        """After each call: ``actions [*, H, A]``, the refined mean action sequence (its first
        action is the one returned)."""

    def planning(self, tensordict: TensorDictBase) -> torch.Tensor:
        batch = tensordict.batch_size
        a_shape = self.action_spec.shape
        h, c = self.planning_horizon, self.num_candidates
        dev = tensordict.device or self.action_spec.device
        mean = torch.zeros(*batch, 1, h, *a_shape, device=dev)
        previous = self.last_plan.get("actions")
        if self.warm_start and previous is not None and previous.shape == (*batch, h, *a_shape):
            shifted = torch.cat([previous[..., 1:, :], previous[..., -1:, :]], dim=-2).to(dev)  # [*batch, H, A]
            first = tensordict.get("is_init", None)
            if first is not None:
                first = first.reshape(*batch, *([1] * (1 + len(a_shape)))).to(dev)
                shifted = torch.where(first, torch.zeros_like(shifted), shifted)
            mean = shifted.unsqueeze(len(batch))
        std = torch.full_like(mean, self.init_std)
        start = tensordict.unsqueeze(-1).expand(*batch, c).to_tensordict()
        cand_dim = len(batch)
        for _ in range(self.optim_steps):
            noise = torch.randn(*batch, c, h, *a_shape, generator=self.generator, device=dev)
            actions = self.action_spec.project(mean + std * noise)
            rollout = self.env.rollout(
                max_steps=h,
                policy=ActionSequence(actions, self.planning_action_key),
                auto_reset=False,
                tensordict=start.clone(),
                break_when_any_done=False,
            )
            returns = rollout.get(self.reward_key).sum(dim=cand_dim + 1)  # [*batch, C, 1]
            mean, std = self._refine(actions, returns, cand_dim)
        self.last_plan = {"actions": mean[..., 0, :, :]}  # [*batch, H, A]: the refined mean sequence
        return mean[..., 0, 0, :]

    def _refine(self, actions: torch.Tensor, returns: torch.Tensor, cand_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``actions [*batch, C, H, A]``, ``returns [*batch, C, 1]`` -> the refined ``(mean, std)``,
        each ``[*batch, 1, H, A]``: MPPI's softmax over standardised returns."""
        z = (returns - returns.mean(cand_dim, keepdim=True)) / (returns.std(cand_dim, keepdim=True) + 1e-8)
        w = (z / self.temperature).softmax(dim=cand_dim)
        w = w.view(*w.shape[: cand_dim + 1], *([1] * (actions.ndim - cand_dim - 1)))
        mean = (w * actions).sum(cand_dim, keepdim=True)
        std = (w * (actions - mean).pow(2)).sum(cand_dim, keepdim=True).sqrt().clamp_min(self.min_std)
        return mean, std


class ReturnCEMPlanner(ReturnMPPIPlanner):
    """The cross-entropy method on imagined returns: like :class:`ReturnMPPIPlanner` (seeded
    generator, ``init_std``, ``min_std``, ``warm_start``), but each refinement moves the Gaussian
    to the mean and std of the ``top_k`` candidates by return (the elites).

    TorchRL's ``CEMPlanner`` (which ``recipes/plan.py push`` uses by default) starts every call at mean
    0 and std 1 over the whole action box; this one can start at the previous plan with a small
    std (``warm_start=True, init_std=0.2``), so that its candidates stay near the motion being
    carried out.

    Args:
        top_k: elites per refinement (``<= num_candidates``); the other arguments are
            :class:`ReturnMPPIPlanner`'s (``temperature`` is not used).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> from torchrl_compas.envs import COMPASEnv
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), Bounded(-1.0, 1.0, shape=(2,)))
        >>> env = COMPASEnv(wm, torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8), seed=0)
        >>> planner = ReturnCEMPlanner(env, 2, 2, 16, top_k=4, generator=torch.Generator().manual_seed(0))
        >>> planner(env.reset())["action"].shape
        torch.Size([2])
    """

    def __init__(self, env: EnvBase, planning_horizon: int, optim_steps: int, num_candidates: int, *,
                 top_k: int = 8, **kwargs) -> None:  # fmt: skip
        super().__init__(env, planning_horizon, optim_steps, num_candidates, **kwargs)
        if not 1 <= int(top_k) <= self.num_candidates:
            raise ValueError(f"top_k must lie in [1, num_candidates={self.num_candidates}]; got {top_k}.")
        self.top_k = int(top_k)

    def _refine(self, actions: torch.Tensor, returns: torch.Tensor, cand_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
        idx = returns.topk(self.top_k, dim=cand_dim).indices  # [*batch, k, 1]
        idx = idx.view(*idx.shape[: cand_dim + 1], *([1] * (actions.ndim - cand_dim - 1))).expand(
            *idx.shape[: cand_dim + 1], *actions.shape[cand_dim + 1 :]
        )
        elites = actions.gather(cand_dim, idx)
        mean = elites.mean(cand_dim, keepdim=True)
        std = elites.std(cand_dim, keepdim=True, correction=0).clamp_min(self.min_std)
        return mean, std
