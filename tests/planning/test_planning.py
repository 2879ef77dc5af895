from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, OneHot
from torchrl.envs.utils import check_env_specs

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.config import TokenizerConfig
from torchrl_compas.envs import COMPASEnv, make_env
from torchrl_compas.planning import CEMPlanner, ReturnCEMPlanner, ReturnMPPIPlanner, planning_policy

TARGET = torch.tensor([0.7, -0.4, 0.2])


class WriteAction(nn.Module):
    """Toy dynamics: the next state's first slot holds the action."""

    def forward(self, slots, action):
        nxt = slots.clone()
        nxt[..., 0, : action.shape[-1]] = action
        return nxt


class KnownReward(nn.Module):
    """Reward -||a - TARGET||^2 read from the state written by WriteAction (or, discrete:
    the one-hot's entry 2)."""

    def __init__(self, discrete: bool):
        super().__init__()
        self.discrete = discrete

    def forward(self, slots):
        a = slots[..., 0, :3]
        if self.discrete:
            return a[..., 2:3]
        return -(a - TARGET).pow(2).sum(-1, keepdim=True)


def _toy_env(discrete: bool, seed: int = 0) -> COMPASEnv:
    torch.manual_seed(0)
    transition = TensorDictModule(WriteAction(), in_keys=["slots", "action"], out_keys=[("next", "slots")])
    reward = TensorDictModule(KnownReward(discrete), in_keys=[("next", "slots")], out_keys=[("next", "reward")])
    spec = OneHot(3) if discrete else Bounded(-1.0, 1.0, shape=(3,))
    cfg = COMPASConfig.tiny()
    wm = make_compas_world_model(cfg, spec, transition=transition, reward_model=reward)
    frames = torch.randint(0, 256, (3, 3, 16, 16), dtype=torch.uint8)
    return COMPASEnv(wm, frames, seed=seed)


@pytest.mark.parametrize("make", ["cem", "return_cem", "mppi"])
def test_planner_finds_the_rewarding_continuous_action(make):
    env = _toy_env(discrete=False)
    torch.manual_seed(0)
    if make == "cem":
        planner = CEMPlanner(env, planning_horizon=2, optim_steps=6, num_candidates=200, top_k=20)
    elif make == "return_cem":
        planner = ReturnCEMPlanner(env, planning_horizon=2, optim_steps=6, num_candidates=200, top_k=20,
                                   generator=torch.Generator().manual_seed(0))  # fmt: skip
    else:
        planner = ReturnMPPIPlanner(
            env, planning_horizon=2, optim_steps=6, num_candidates=200, generator=torch.Generator().manual_seed(0)
        )
    action = planner(env.reset())["action"]
    assert action.shape == (3,)
    assert (action - TARGET).abs().max() < 0.15, action


def test_mppi_warm_start_begins_at_the_shifted_previous_plan_and_restarts_at_is_init():
    """Two identical candidates (no spread) make a call return its initial mean's first action: the
    previous plan's second action with ``warm_start`` (near TARGET after a planning call), 0
    without it, and 0 again on an episode's first step (``is_init``)."""
    env = _toy_env(discrete=False)
    gen = torch.Generator().manual_seed(0)
    planner = ReturnMPPIPlanner(env, planning_horizon=2, optim_steps=6, num_candidates=200, generator=gen,
                                warm_start=True)  # fmt: skip
    start = env.reset()
    planner(start.clone())
    plan = planner.last_plan["actions"].clone()  # [H, A]
    assert (plan[1] - TARGET).abs().max() < 0.2, plan
    planner.num_candidates, planner.optim_steps, planner.init_std, planner.min_std = 2, 1, 0.0, 0.0
    assert torch.allclose(planner(start.clone())["action"], plan[1])
    assert torch.allclose(planner(start.clone().set("is_init", torch.ones(1, dtype=torch.bool)))["action"],
                          torch.zeros(3))  # fmt: skip
    planner.warm_start = False
    planner.last_plan = {"actions": plan}
    assert torch.allclose(planner(start.clone())["action"], torch.zeros(3))


@pytest.mark.parametrize("make", ["cem", "return_cem", "mppi"])
def test_planner_picks_the_rewarding_discrete_action_and_stays_in_the_spec(make):
    env = _toy_env(discrete=True)
    torch.manual_seed(1)
    if make == "cem":
        planner = CEMPlanner(env, planning_horizon=1, optim_steps=4, num_candidates=64, top_k=8)
    elif make == "return_cem":
        planner = ReturnCEMPlanner(env, planning_horizon=1, optim_steps=4, num_candidates=64, top_k=8)
    else:
        planner = ReturnMPPIPlanner(env, planning_horizon=1, optim_steps=4, num_candidates=64)
    out = planner(env.reset())
    action = out["action"]
    assert env.action_spec.is_in(action) and ((action >= 0) & (action <= 1)).all()
    assert int(action.argmax()) == 2
    assert torch.equal(env.model_action(action), torch.tensor([0.0, 0.0, 1.0]))


def test_planning_policy_acts_on_pixels_within_the_spec():
    env = _toy_env(discrete=False)
    planner = ReturnMPPIPlanner(env, planning_horizon=2, optim_steps=2, num_candidates=16)
    policy = planning_policy(env, planner)
    td = TensorDict(pixels=torch.randint(0, 256, (3, 16, 16), dtype=torch.uint8), batch_size=[])
    action = policy(td)["action"]
    assert action.shape == (3,) and env.action_spec.is_in(action)


def test_return_cem_moves_to_the_elites_and_warm_starts_at_the_shifted_plan():
    """One refinement with all candidates equal but one, the best: with top_k=1 the refined mean
    is that candidate and its std the floor. A warm-started call with no spread (init_std 0)
    returns the previous plan's second action; at ``is_init`` it starts at 0 again."""
    env = _toy_env(discrete=False)
    gen = torch.Generator().manual_seed(0)
    planner = ReturnCEMPlanner(env, planning_horizon=2, optim_steps=6, num_candidates=200, top_k=20, generator=gen,
                               warm_start=True, min_std=0.01)  # fmt: skip
    actions = torch.zeros(4, 2, 3)
    actions[2] = TARGET
    returns = torch.tensor([[-1.0], [-1.0], [0.0], [-1.0]])
    planner.top_k = 1
    mean, std = planner._refine(actions, returns, 0)
    assert torch.equal(mean[0], actions[2]) and torch.equal(std, torch.full((1, 2, 3), 0.01))
    planner.top_k = 20
    start = env.reset()
    planner(start.clone())
    plan = planner.last_plan["actions"].clone()
    assert (plan[1] - TARGET).abs().max() < 0.2, plan
    planner.num_candidates, planner.top_k, planner.optim_steps, planner.init_std, planner.min_std = 2, 2, 1, 0.0, 0.0
    assert torch.allclose(planner(start.clone())["action"], plan[1])
    assert torch.allclose(planner(start.clone().set("is_init", torch.ones(1, dtype=torch.bool)))["action"],
                          torch.zeros(3))  # fmt: skip


def test_bad_planner_arguments():
    env = _toy_env(discrete=False)
    with pytest.raises(ValueError, match="num_candidates must be >= 1; got 0"):
        ReturnMPPIPlanner(env, planning_horizon=2, optim_steps=1, num_candidates=0)
    with pytest.raises(ValueError, match="temperature must be > 0"):
        ReturnMPPIPlanner(env, planning_horizon=2, optim_steps=1, num_candidates=4, temperature=0.0)
    with pytest.raises(ValueError, match=r"top_k must lie in \[1, num_candidates=4\]; got 5"):
        ReturnCEMPlanner(env, planning_horizon=2, optim_steps=1, num_candidates=4, top_k=5)


@pytest.mark.parametrize("discrete", [False, True])
def test_an_env_on_a_custom_transition_advertises_what_it_steps(discrete):
    """The env reads its observations from the transition's keys: a custom transition that writes
    only ("next", "slots") gives an env without tokens (before, any transition= other than the
    slot head made the env advertise tokens it never produced, and check_env_specs failed)."""
    env = _toy_env(discrete)
    assert not env.token_dynamics and "tokens" not in env.observation_spec.keys()
    check_env_specs(env)


def test_planned_actions_fit_the_real_env_and_set_specs_from_env_works():
    """TorchRL conventions: the policy's actions are in the real env's action spec (a bool
    OneHot), and Dreamer's ``model_env.set_specs_from_env(real_env)`` leaves a working env
    (before: a float vector, is_in False; and argmax() on bool actions raised)."""
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=20, vocab_size=32, hidden=16)
    wm = make_compas_world_model(cfg, OneHot(20)).eval()
    frames = torch.randint(0, 256, (4, 3, 20, 20), dtype=torch.uint8)
    real = make_env("shapes", 20, max_steps=3)
    env = COMPASEnv(wm, frames, seed=0)
    policy = planning_policy(env, ReturnMPPIPlanner(env, 1, 1, 4), action_spec=real.action_spec)
    action = policy(real.reset())["action"]
    assert action.dtype == torch.bool and real.action_spec.is_in(action) and int(action.sum()) == 1
    model_env = COMPASEnv(wm, frames, seed=0)
    model_env.set_specs_from_env(real)
    assert model_env.rollout(2)["next", "slots"].shape == (2, 3, 16)
    with warnings.catch_warnings():  # TorchRL 0.14.1 warns for a module policy in an env without is_init
        warnings.simplefilter("error", FutureWarning)
        collector = Collector(real, policy, frames_per_batch=3, total_frames=3)
        batch = next(iter(collector))
        collector.shutdown()
    assert real.action_spec.is_in(batch["action"]) and batch["is_init"].reshape(-1).tolist() == [True, False, False]
