from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded
from torchrl.envs.model_based import WorldModelEnv
from torchrl.modules import WorldModel
from torchrl.modules.planners import CEMPlanner

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.envs import COMPASEnv, TorchRLWorldModelEnv


def _model_and_base():
    torch.manual_seed(0)
    wm = make_compas_world_model(COMPASConfig.tiny(), Bounded(-1.0, 1.0, shape=(4,))).eval()
    frames = torch.randint(0, 256, (3, 3, 16, 16), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    return wm, frames, COMPASEnv(wm, frames)  # the reference env: its specs only


def test_torchrl_world_model_env_still_fails_on_an_action_vector():
    """TorchRL 0.14.1's WorldModelEnv expands a [A] action spec with the batch size alone (the
    fault TorchRLWorldModelEnv works around). When this test fails, TorchRL has fixed it."""
    wm, _, base = _model_and_base()
    with pytest.raises(ValueError, match="must match"):
        WorldModelEnv(wm.as_torchrl(decoder=False), base)


@torch.no_grad()
def test_a_rollout_of_the_torchrl_env_is_the_model_s_rollout():
    wm, frames, base = _model_and_base()
    tw = wm.as_torchrl(decoder=False)
    env = TorchRLWorldModelEnv(tw, base)
    assert isinstance(env, WorldModelEnv) and env.batch_size == torch.Size([])
    assert set(env.observation_spec.keys()) == {"slots", "tokens"} and env.action_spec.shape == (4,)
    actions = torch.rand(3, 2, 4, generator=torch.Generator().manual_seed(1)) * 2 - 1  # [B, k, A]
    with wm.fixed_slot_init(0):
        start = tw.encode(TensorDict(pixels=frames, batch_size=[3]))
        td = env.reset(start.select("slots", "tokens"))  # any leading batch: a planner's candidates
        assert td["done"].shape == (3, 1) and not td["done"].any()
        steps = []
        for j in range(2):
            td = env.step(td.set("action", actions[:, j]))
            steps.append(td["next"])
            td = td["next"].clone()
        expected = wm.rollout(start.select("slots"), actions)
    for j, out in enumerate(steps):
        assert torch.equal(out["slots"], expected["slots"][:, j]) and torch.equal(
            out["tokens"], expected["tokens"][:, j]
        )
        assert torch.equal(out["reward"], expected["reward"][:, j]) and out["done"].shape == (3, 1)
    with pytest.raises(RuntimeError, match="requires a tensordict carrying the initial latent"):
        env.reset()


def test_torchrl_cem_planner_plans_on_it():
    """TorchRL's own CEMPlanner on our encoder and dynamics: with a reward that peaks at the
    action 0.5 (a reward head reading the action), it plans that action."""
    wm, frames, base = _model_and_base()
    target = torch.full((4,), 0.5)
    reward = TensorDictModule(
        lambda a: -((a - target) ** 2).sum(-1, keepdim=True), in_keys=["action"], out_keys=[("next", "reward")]
    )
    tw = WorldModel(wm.as_torchrl().encoder, wm.get_transition_model_operator(), reward)
    env = TorchRLWorldModelEnv(tw, base)
    torch.manual_seed(0)
    planner = CEMPlanner(env, planning_horizon=1, optim_steps=6, num_candidates=64, top_k=8)
    with torch.no_grad():
        start = tw.encode(TensorDict(pixels=frames[:1], batch_size=[1])).select("slots", "tokens")
        action = planner(start)["action"]
    assert action.shape == (1, 4)
    assert (action - target).abs().max() < 0.2, action
