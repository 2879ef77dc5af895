from __future__ import annotations

import pytest
import torch

from tests.planning.test_planning import TARGET, _toy_env
from torchrl_compas.planning import PLANNERS, CEMPlanner, ReturnCEMPlanner, ReturnMPPIPlanner, make_planner


def test_cem_is_torchrls_cem_planner_with_the_given_settings():
    planner = make_planner("cem", _toy_env(discrete=False), horizon=2, optim_steps=5, candidates=40, top_k=6,
                           generator=torch.Generator().manual_seed(0), init_std=0.3)  # fmt: skip
    assert type(planner) is CEMPlanner
    assert (planner.planning_horizon, planner.optim_steps, planner.num_candidates, planner.top_k) == (2, 5, 40, 6)


@pytest.mark.parametrize("kind", ["cem", "return_cem"])
def test_warm_started_cem_and_return_cem_are_return_cem_planners(kind):
    gen = torch.Generator().manual_seed(0)
    warm = kind == "cem"  # TorchRL's CEMPlanner cannot warm-start: "cem" turns into ReturnCEMPlanner
    planner = make_planner(kind, _toy_env(discrete=False), horizon=3, optim_steps=2, candidates=16, top_k=4,
                           generator=gen, init_std=0.2, warm_start=warm)  # fmt: skip
    assert type(planner) is ReturnCEMPlanner
    assert (planner.planning_horizon, planner.optim_steps, planner.num_candidates, planner.top_k) == (3, 2, 16, 4)
    assert planner.generator is gen and planner.init_std == 0.2 and planner.warm_start is warm


def test_mppi_is_return_mppi_planner_with_the_given_settings():
    gen = torch.Generator().manual_seed(0)
    planner = make_planner("mppi", _toy_env(discrete=False), horizon=4, optim_steps=3, candidates=8, top_k=2,
                           generator=gen, init_std=0.5, warm_start=True)  # fmt: skip
    assert type(planner) is ReturnMPPIPlanner
    assert (planner.planning_horizon, planner.optim_steps, planner.num_candidates) == (4, 3, 8)
    assert planner.generator is gen and planner.init_std == 0.5 and planner.warm_start is True


@pytest.mark.parametrize("kind", PLANNERS)
def test_the_factory_plans_as_the_class_built_by_hand(kind):
    """Same settings and seeds: the same action as the constructor called directly."""
    env = _toy_env(discrete=False)
    settings = dict(horizon=2, optim_steps=4, candidates=64, top_k=8)
    torch.manual_seed(0)
    built = make_planner(kind, env, **settings, generator=torch.Generator().manual_seed(1))
    made = built(env.reset())["action"]
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    if kind == "cem":
        by_hand = CEMPlanner(env, 2, 4, 64, 8)
    elif kind == "return_cem":
        by_hand = ReturnCEMPlanner(env, 2, 4, 64, top_k=8, generator=gen)
    else:
        by_hand = ReturnMPPIPlanner(env, 2, 4, 64, generator=gen)
    assert torch.equal(made, by_hand(env.reset())["action"])
    assert (made - TARGET).abs().max() < 0.5  # and it plans towards the rewarded action


def test_bad_kind_names_the_kind_and_the_choices():
    with pytest.raises(ValueError, match=r"unknown planner kind 'beam'; choose one of cem, return_cem, mppi"):
        make_planner("beam", _toy_env(discrete=False), horizon=2, optim_steps=1, candidates=4)
