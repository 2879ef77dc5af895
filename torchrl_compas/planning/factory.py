"""One place that builds a planner from its name: TorchRL's CEM, :class:`ReturnCEMPlanner` or
:class:`ReturnMPPIPlanner`, with the settings the recipes and experiments share."""

from __future__ import annotations

from typing import Literal

import torch
from torchrl.envs import EnvBase
from torchrl.modules.planners import CEMPlanner, MPCPlannerBase

from torchrl_compas.planning.mppi import ReturnCEMPlanner, ReturnMPPIPlanner

PlannerKind = Literal["cem", "return_cem", "mppi"]
PLANNERS: tuple[str, ...] = ("cem", "return_cem", "mppi")
"""The kinds :func:`make_planner` builds."""


def make_planner(
    kind: PlannerKind,
    env: EnvBase,
    *,
    horizon: int,
    optim_steps: int,
    candidates: int,
    top_k: int = 8,
    generator: torch.Generator | None = None,
    init_std: float = 1.0,
    warm_start: bool = False,
) -> MPCPlannerBase:
    """A planner over the model-based ``env`` (e.g. :class:`~torchrl_compas.envs.COMPASEnv`),
    from its name.

    - ``"cem"``: the cross-entropy method. TorchRL's ``CEMPlanner`` (``top_k`` elites; every call
      starts at mean 0, std 1 and draws from the global generator: ``generator`` and ``init_std``
      are not used), unless ``warm_start``, which TorchRL's cannot do: then
      :class:`ReturnCEMPlanner` with ``init_std``, ``generator`` and the warm start.
    - ``"return_cem"``: :class:`ReturnCEMPlanner` (``top_k`` elites), warm-started or not.
    - ``"mppi"``: :class:`ReturnMPPIPlanner` (``top_k`` is not used).

    Args:
        kind: one of :data:`PLANNERS`.
        env: the env to imagine in; its action spec is the one searched.
        horizon: ``H``, imagined steps per candidate sequence.
        optim_steps: refinements per call.
        candidates: action sequences per refinement.
        top_k: CEM's elites per refinement.
        generator: seeds the candidate noise of :class:`ReturnCEMPlanner` and
            :class:`ReturnMPPIPlanner` (default: the global generator).
        init_std: their initial action std.
        warm_start: start each call at the previous plan shifted by one step (see
            :class:`ReturnMPPIPlanner`).

    Examples:
        >>> from torchrl.data import Bounded
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> from torchrl_compas.envs import COMPASEnv
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), Bounded(-1.0, 1.0, shape=(2,)))
        >>> env = COMPASEnv(wm, torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8), seed=0)
        >>> planner = make_planner("mppi", env, horizon=2, optim_steps=2, candidates=16,
        ...                        generator=torch.Generator().manual_seed(0), init_std=0.2, warm_start=True)
        >>> type(planner).__name__, planner.init_std
        ('ReturnMPPIPlanner', 0.2)
        >>> planner(env.reset())["action"].shape
        torch.Size([2])
        >>> type(make_planner("cem", env, horizon=2, optim_steps=2, candidates=16, top_k=4)).__name__
        'CEMPlanner'
    """
    if kind == "cem" and not warm_start:
        return CEMPlanner(env, horizon, optim_steps, candidates, top_k)
    if kind in ("cem", "return_cem"):
        return ReturnCEMPlanner(env, horizon, optim_steps, candidates, top_k=top_k, generator=generator,
                                init_std=init_std, warm_start=warm_start)  # fmt: skip
    if kind == "mppi":
        return ReturnMPPIPlanner(env, horizon, optim_steps, candidates, generator=generator, init_std=init_std,
                                 warm_start=warm_start)  # fmt: skip
    raise ValueError(f"make_planner: unknown planner kind {kind!r}; choose one of {', '.join(PLANNERS)}.")
