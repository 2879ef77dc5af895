from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot
from torchrl.envs.utils import check_env_specs

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.config import DynamicsConfig
from torchrl_compas.envs import COMPASEnv
from torchrl_compas.planning import ActionSequence


def _wm(kind="tokens", discrete=True, seed=0):
    torch.manual_seed(seed)
    cfg = COMPASConfig.tiny()
    cfg.dynamics = DynamicsConfig(kind=kind, layers=1, heads=2, width=16)
    return make_compas_world_model(cfg, OneHot(4) if discrete else Bounded(-1.0, 1.0, shape=(5,)))


def _frames(n=4, seed=0):
    return torch.randint(0, 256, (n, 3, 16, 16), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("kind", ["tokens", "slots"])
@pytest.mark.parametrize("discrete", [True, False])
def test_check_env_specs(kind, discrete):
    env = COMPASEnv(_wm(kind, discrete), _frames(), seed=0)
    check_env_specs(env)
    td = env.rollout(4)
    assert td["next", "slots"].shape == (4, 3, 16) and td["next", "reward"].shape == (4, 1)
    assert ("next", "tokens") in td.keys(True) if kind == "tokens" else "tokens" not in td.keys()
    assert env.batch_size == torch.Size([])
    low = 0.0 if discrete else -1.0
    assert (td["action"] >= low).all() and (td["action"] <= 1).all()


def test_imagined_rollouts_are_deterministic_under_a_seed():
    actions = torch.eye(4)[[0, 3, 1]]

    def run(seed, global_seed):
        env = COMPASEnv(_wm(), _frames(), seed=seed)
        torch.manual_seed(global_seed)  # must not matter: the env's seed decides
        return env.rollout(3, policy=ActionSequence(actions))

    a, b, c = run(0, 1), run(0, 2), run(1, 1)
    assert torch.equal(a["next", "slots"], b["next", "slots"]) and torch.equal(a["next", "tokens"], b["next", "tokens"])
    assert not torch.equal(a["slots"], c["slots"])


def test_steps_follow_the_world_model_and_batches_pass_through():
    wm = _wm().eval()
    env = COMPASEnv(wm, _frames(), seed=0, decode_pixels=True)
    start = env.reset(TensorDict(pixels=_frames(2, seed=5), batch_size=[2]))
    assert start.batch_size == (2,) and start["pixels"].shape == (2, 3, 16, 16)
    action = torch.tensor([[0.1, 0.9, 0.3, 0.2], [0.8, 0.1, 0.0, 0.3]])  # argmax 1 and 0
    out = env.step(start.set("action", action))["next"]
    wm.slot_encoder.fixed_init_seed = 1  # what the env uses for re-encoding (seed + 1)
    expected = wm(TensorDict(slots=start["slots"], action=torch.eye(4)[[1, 0]], batch_size=[2]))["next"]
    wm.slot_encoder.fixed_init_seed = None
    assert torch.equal(out["tokens"], expected["tokens"])
    torch.testing.assert_close(out["slots"], expected["slots"])
    torch.testing.assert_close(out["reward"], expected["reward"])
    torch.testing.assert_close(out["pixels"], wm.decode(expected["tokens"]))


def test_reset_needs_an_observation_and_decoding_needs_tokens():
    with pytest.raises(ValueError, match="COMPASEnv.reset needs a real observation"):
        COMPASEnv(_wm()).reset()
    with pytest.raises(ValueError, match="decode_pixels=True needs token dynamics"):
        COMPASEnv(_wm("slots"), _frames(), decode_pixels=True)
    with pytest.raises(ValueError, match=r"action_spec must have shape \[4\]"):
        COMPASEnv(_wm(), _frames(), action_spec=Bounded(0.0, 1.0, shape=(3,)))
