"""Bad input raises ValueError/KeyError naming the value, the expectation and the fix."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot

from tests.conftest import make_batch
from torchrl_compas import COMPASLoss, make_compas_world_model
from torchrl_compas.config import SlotEncoderConfig


def _loss(world_model, td):
    return COMPASLoss(world_model)(td)


def test_channels_last_pixels(world_model, cfg):
    td = make_batch(cfg)
    td["pixels"] = td["pixels"].permute(0, 2, 3, 1).contiguous()
    with pytest.raises(
        ValueError,
        match=r"pixels must have shape \[\*, 3, 16, 16\]; got torch.uint8 \[4, 16, 16, 3\] \(channels last\? .*permute",
    ):
        _loss(world_model, td)


def test_wrongly_sized_pixels(world_model, cfg):
    td = make_batch(cfg)
    td["pixels"] = torch.zeros(4, 3, 20, 20, dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"got torch.uint8 \[4, 3, 20, 20\] \(resize frames to 16x16"):
        _loss(world_model, td)


def test_wrong_dtype(world_model, cfg):
    td = make_batch(cfg)
    td["pixels"] = td["pixels"].long()
    with pytest.raises(
        ValueError, match=r"pixels must be uint8 \(0..255\) or floating point in \[0, 1\]; got torch.int64"
    ):
        _loss(world_model, td)


def test_float_out_of_range(world_model, cfg):
    td = make_batch(cfg)
    td["pixels"] = td["pixels"].float()
    with pytest.raises(
        ValueError, match=r"float pixels must lie in \[0, 1\]; got values in \[0, 25\d\].*Divide 0..255 frames by 255"
    ):
        _loss(world_model, td)


def test_float_pixels_in_range_are_accepted(world_model, cfg):
    td = make_batch(cfg)
    td["pixels"] = td["pixels"].float() / 255
    td["next", "pixels"] = td["next", "pixels"].double() / 255
    out = _loss(world_model, td)
    assert torch.isfinite(out["loss_reconstruction"])


def test_action_of_the_wrong_size(world_model, cfg):
    td = make_batch(cfg, action_size=4)
    with pytest.raises(
        ValueError,
        match=r"action must have shape \[4, 6\]; got torch.float32 \[4, 4\] "
        r"\(the world model was built for an action_spec of size 6",
    ):
        _loss(world_model, td)


def test_integer_action_indices(world_model, cfg):
    td = make_batch(cfg)
    td["action"] = td["action"].argmax(-1)
    with pytest.raises(
        ValueError, match=r"integer action indices\? one-hot encode them with torch.nn.functional.one_hot\(action, 6\)"
    ):
        _loss(world_model, td)


def test_missing_key(world_model, cfg):
    td = make_batch(cfg)
    del td["next", "pixels"]
    with pytest.raises(KeyError, match=r"Missing key \('next', 'pixels'\) \(frame t\+1 .*present keys: .*set_keys"):
        _loss(world_model, td)


def test_missing_slots_in_transition(world_model):
    with pytest.raises(KeyError, match=r"Missing key 'slots' \(slots \[\*, K, D\]\)"):
        world_model(TensorDict(action=torch.eye(6)[:2], batch_size=[2]))


def test_wrong_tokens(world_model):
    with pytest.raises(ValueError, match=r"tokens must have shape \[\*, 16\] \(N tokens per frame\); got \[2, 15\]"):
        world_model.decode(torch.zeros(2, 15, dtype=torch.long))
    with pytest.raises(
        ValueError, match=r"tokens must be an integer tensor \[\*, 16\] of token indices; got torch.float32"
    ):
        world_model.decode(torch.zeros(2, 16))


@pytest.mark.parametrize(
    "make, what",
    [
        (lambda a: torch.randn_like(a), "continuous"),
        (lambda a: torch.zeros_like(a), "all-zero"),
        (lambda a: a + a.roll(1, -1), "two ones"),
    ],
)
def test_a_one_hot_model_takes_one_hot_actions_only(world_model, cfg, make, what):
    td = make_batch(cfg)
    td["action"] = make(td["action"])
    with pytest.raises(ValueError, match=r"action must be one-hot .* 4 of 4 rows are not"):
        _loss(world_model, td)
    slots = torch.zeros(4, cfg.slots.num_slots, cfg.slots.slot_dim)
    with pytest.raises(ValueError, match=r"must be one-hot"):
        world_model(TensorDict(slots=slots, action=td["action"], batch_size=[4]))


def test_nan_actions_are_refused_even_for_continuous_models(cfg):

    wm = make_compas_world_model(cfg, Bounded(-1, 1, shape=(6,)))
    td = make_batch(cfg, discrete=False)
    COMPASLoss(wm)(td)  # continuous actions are fine there
    td["action"][1, 2] = float("nan")
    with pytest.raises(ValueError, match=r"action holds NaN or inf values"):
        COMPASLoss(wm)(td)


def test_an_empty_batch_is_an_error_not_nan(world_model, cfg):
    td = make_batch(cfg)[:0]
    with pytest.raises(ValueError, match=r"empty batch"):
        _loss(world_model, td)
    with pytest.raises(ValueError, match=r"empty batch"):
        COMPASLoss(world_model).tokenizer_losses(td)


def test_token_ids_outside_the_vocabulary(world_model, cfg):
    v = cfg.tokenizer.vocab_size
    for bad in (v, -1, 10000):
        tokens = torch.zeros(2, 16, dtype=torch.long)
        tokens[1, 3] = bad
        with pytest.raises(ValueError, match=rf"tokens must be token ids in \[0, {v}\) .*got values in"):
            world_model.decode(tokens)


def test_reward_of_the_wrong_shape(cfg):

    wm = make_compas_world_model(cfg, OneHot(6))
    td = make_batch(cfg)
    td["next", "reward"] = torch.zeros(4, 2)
    with pytest.raises(ValueError, match=r"one reward per transition, shape \[4, 1\].*got \[4, 2\]"):
        COMPASLoss(wm, reward_coef=1.0)(td)
    td["next", "reward"] = torch.zeros(4)  # [*] is fine: reshaped to [*, 1]
    assert torch.isfinite(COMPASLoss(wm, reward_coef=1.0)(td)["loss_reward"])


def test_degenerate_settings(world_model, cfg):

    with pytest.raises(ValueError, match=r"next_tokens_coef must be a finite number >= 0; got inf"):
        COMPASLoss(world_model, next_tokens_coef=float("inf"))
    with pytest.raises(ValueError, match=r"epsilon must be a small positive number"):
        SlotEncoderConfig(epsilon=-1.0)
    with pytest.raises(ValueError, match=r"action_spec has 0 actions"):
        make_compas_world_model(cfg, OneHot(0))
