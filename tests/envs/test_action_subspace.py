from __future__ import annotations

import math

import pytest
import torch
from torchrl.data import Composite, OneHot
from torchrl.envs import TransformedEnv

from tests.planning.test_planning import TARGET, _toy_env
from torchrl_compas.envs import make_env
from torchrl_compas.envs.action_subspace import ActionSubspace
from torchrl_compas.envs.trifinger import FINGER_Z
from torchrl_compas.envs.trifinger_expert import LOW, PARKED, one_fingertip_subspace
from torchrl_compas.planning import ReturnCEMPlanner


def test_the_outer_action_fills_the_free_dimensions_and_the_rest_is_held():
    t = ActionSubspace([2, 0], torch.tensor([9.0, 0.5, 9.0, -1.0]))
    out = t.full_action(torch.tensor([[0.1, 0.2], [0.3, 0.4]]))
    assert torch.equal(out, torch.tensor([[0.2, 0.5, 0.1, -1.0], [0.4, 0.5, 0.3, -1.0]]))
    with pytest.raises(ValueError, match=r"reads actions \[\*, 2\]; got \(3,\)"):
        t.full_action(torch.zeros(3))


def test_a_wrapped_env_searches_the_subspace_and_steps_the_full_action():
    """The toy env writes its action into the first slot: the wrapped env receives the full
    action (held dimension included), the caller keeps the outer one, and the spec is the free
    dimensions' box."""
    env = TransformedEnv(_toy_env(discrete=False), ActionSubspace([0, 2], torch.tensor([0.0, -0.4, 0.0])))
    spec = env.action_spec
    assert spec.shape == (2,) and spec.space.low.tolist() == [-1.0, -1.0] and spec.space.high.tolist() == [1.0, 1.0]
    td = env.reset()
    td["action"] = torch.tensor([0.5, -0.25])
    out = env.step(td)
    assert out["action"].tolist() == [0.5, -0.25]
    assert out["next", "slots"][0, :3].tolist() == pytest.approx([0.5, -0.4, -0.25])
    # a planner in the subspace finds the best action there; here the held value is TARGET's own
    gen = torch.Generator().manual_seed(0)
    planner = ReturnCEMPlanner(env, planning_horizon=1, optim_steps=6, num_candidates=200, top_k=20, generator=gen)
    action = planner(env.reset())["action"]
    assert action.shape == (2,) and (action - TARGET[[0, 2]]).abs().max() < 0.1, action


def test_bad_subspaces_are_refused():
    with pytest.raises(ValueError, match=r"distinct dimensions in \[0, 3\); got \[0, 0\]"):
        ActionSubspace([0, 0], torch.zeros(3))
    with pytest.raises(ValueError, match=r"distinct dimensions in \[0, 3\); got \[3\]"):
        ActionSubspace([3], torch.zeros(3))
    with pytest.raises(ValueError, match="one action"):
        ActionSubspace([0], torch.zeros(2, 3))
    with pytest.raises(ValueError, match="fixed holds 4 values; the env's action has 3"):
        _ = TransformedEnv(_toy_env(discrete=False), ActionSubspace([0], torch.zeros(4))).action_spec
    one_hot = Composite(full_action_spec=Composite(action=OneHot(3)))
    with pytest.raises(TypeError, match="needs a Bounded action spec; got OneHot"):
        ActionSubspace([0], torch.zeros(3)).transform_input_spec(one_hot)


def test_one_fingertip_subspace_moves_fingertip_0_and_parks_the_others():
    t = one_fingertip_subspace()
    assert t.free.tolist() == [0, 1, 2]
    env = TransformedEnv(make_env("trifinger_push", 32, max_episode_steps=12), t)
    assert env.action_spec.shape == (3,)
    td = env.reset()
    for _ in range(12):  # 12 control periods: each closes about 36% of the way to the targets
        td["action"] = torch.tensor([0.5, -0.5, -0.2])
        td = env.step(td)["next"]
    tips = td["fingertip_positions"]  # [3, 3] (m)
    for i in (1, 2):  # held above their start spots (angle 2 pi i / 3, radius 0.12 m), rising to PARKED
        a = 2 * math.pi * i / 3
        assert tips[i, :2].tolist() == pytest.approx([0.12 * math.cos(a), 0.12 * math.sin(a)], abs=0.01)
        assert tips[i, 2] > 0.13 and tips[i, 2] <= PARKED + 1e-3
    assert tips[0, :2].tolist() == pytest.approx([0.07, -0.07], abs=0.01)  # 0.5 and -0.5 of 0.14 m
    with pytest.raises(ValueError, match="finger must be 0, 1 or 2; got 3"):
        one_fingertip_subspace(3)
    # with a height, fingertip 0's target height is held there: 2 free dimensions
    flat = one_fingertip_subspace(height=LOW)
    assert flat.free.tolist() == [0, 1]
    z = flat.full_action(torch.tensor([0.1, 0.2]))[2]
    assert (z + 1) / 2 * (FINGER_Z[1] - FINGER_Z[0]) + FINGER_Z[0] == pytest.approx(LOW)
    with pytest.raises(ValueError, match=r"height must lie in \[0.02, 0.16\] m; got 0.3"):
        one_fingertip_subspace(height=0.3)
