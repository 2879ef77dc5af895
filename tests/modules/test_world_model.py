from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Categorical, OneHot
from torchrl.modules import WorldModelWrapper

from tests.conftest import make_batch, sharpen
from torchrl_compas import COMPASConfig, COMPASKeys, COMPASLoss, make_compas_world_model
from torchrl_compas.baselines import CSWMConfig, make_cswm_world_model
from torchrl_compas.config import DynamicsConfig
from torchrl_compas.modules import (
    ActionSlotTransformerModule,
    COMPASTransition,
    SlotEncoderModule,
    SlotSpaceTransition,
    TokenizerModule,
)
from torchrl_compas.protocol import SlotWorldModel


def test_is_a_world_model_wrapper_with_reachable_components(world_model):
    assert isinstance(world_model, WorldModelWrapper)
    assert isinstance(world_model.tokenizer, TokenizerModule)
    assert isinstance(world_model.slot_encoder, SlotEncoderModule)
    assert isinstance(world_model.transformer, ActionSlotTransformerModule)
    assert isinstance(world_model.get_transition_model_operator(), COMPASTransition)
    assert world_model.get_transition_model_operator().slot_encoder is world_model.slot_encoder
    assert world_model.get_reward_operator() is world_model.reward_model
    assert world_model.in_keys == ["slots", "action"]
    assert ("next", "slots") in world_model.out_keys and ("next", "reward") in world_model.out_keys
    # every component's parameters are the world model's parameters (one optimiser sees all)
    ids = {id(p) for p in world_model.parameters()}
    for part in (world_model.tokenizer, world_model.slot_encoder, world_model.transformer):
        assert all(id(p) in ids for p in part.parameters())


@pytest.mark.parametrize("batch_shape", [(), (3,), (2, 3)])
def test_encode_transition_reward_and_rollout_leading_dims(world_model, cfg, batch_shape):
    td = make_batch(cfg, batch_shape)
    n, k, d = cfg.num_tokens, cfg.slots.num_slots, cfg.slots.slot_dim
    world_model.encode(td)
    assert td["tokens"].shape == (*batch_shape, n)
    assert td["slots"].shape == (*batch_shape, k, d)
    assert td["slot_attention"].shape == (*batch_shape, k, n)
    world_model(td)
    assert td["next", "tokens"].shape == (*batch_shape, n) and td["next", "tokens"].dtype == torch.int64
    assert td["next", "slots"].shape == (*batch_shape, k, d)
    assert td["next", "reward"].shape == (*batch_shape, 1)
    actions = torch.eye(6)[torch.randint(0, 6, (*batch_shape, 4))]
    out = world_model.rollout(make_batch(cfg, batch_shape), actions, decode=True)
    assert out.batch_size == torch.Size([*batch_shape, 4])
    assert out["pixels"].shape == (*batch_shape, 4, 3, 16, 16)


def test_transition_generates_with_the_cache_and_re_encodes(world_model, cfg):
    sharpen(world_model)
    world_model.eval()
    td = make_batch(cfg)
    world_model.encode(td)
    world_model(td)
    tr = world_model.transformer
    expected = tr.generate(td["slots"], td["action"], use_cache=False)
    assert torch.equal(td["next", "tokens"], expected)
    enc = world_model.slot_encoder
    enc.generator = torch.Generator().manual_seed(2)
    world_model(td)
    ref = enc.encode(td["next", "tokens"], generator=torch.Generator().manual_seed(2))[0]
    assert torch.allclose(td["next", "slots"], ref)


def test_rollout_equals_repeated_transitions(world_model, cfg):
    sharpen(world_model)
    world_model.eval()
    world_model.slot_encoder.generator = torch.Generator().manual_seed(0)
    td = make_batch(cfg, (2,))
    world_model.encode(td)
    actions = torch.eye(6)[torch.tensor([[1, 2, 3], [4, 5, 0]])]
    world_model.slot_encoder.generator.manual_seed(9)
    out = world_model.rollout(td, actions)
    world_model.slot_encoder.generator.manual_seed(9)
    slots = td["slots"]
    for j in range(3):
        step = world_model(TensorDict(slots=slots, action=actions[:, j], batch_size=[2]))
        assert torch.equal(step["next", "tokens"], out["tokens"][:, j])
        slots = step["next", "slots"]
        assert torch.allclose(slots, out["slots"][:, j])
    with pytest.raises(ValueError, match=r"actions must have shape \[2\] \+ \[k, 6\]"):
        world_model.rollout(td, actions[0])


def test_action_changes_the_prediction(world_model, cfg):
    sharpen(world_model)
    world_model.eval()
    td = make_batch(cfg, (1,))
    world_model.encode(td)
    tokens = {a: world_model.transformer.generate(td["slots"], torch.eye(6)[[a]]) for a in range(6)}
    assert len({tuple(t.flatten().tolist()) for t in tokens.values()}) > 1


def test_encode_pixels_is_deterministic_under_a_generator(world_model, cfg):
    px = make_batch(cfg)["pixels"]
    t1, s1 = world_model.encode_pixels(px, generator=torch.Generator().manual_seed(0))
    t2, s2 = world_model.encode_pixels(px, generator=torch.Generator().manual_seed(0))
    _, s3 = world_model.encode_pixels(px, generator=torch.Generator().manual_seed(1))
    assert torch.equal(t1, t2) and torch.equal(s1, s2) and not torch.equal(s1, s3)


class _PoolSlots(nn.Module):
    """tokens [*, N] -> slots [*, K, D] by a mean of per-token embeddings (no attention)."""

    def __init__(self, vocab: int, k: int, d: int):
        super().__init__()
        self.k, self.d = k, d
        self.embedding = nn.Embedding(vocab, k * d)

    def forward(self, tokens):
        return self.embedding(tokens).mean(-2).unflatten(-1, (self.k, self.d))


def test_swap_the_slot_encoder(cfg):
    pool = TensorDictModule(_PoolSlots(32, 3, 16), in_keys=["tokens"], out_keys=["slots"])
    wm = make_compas_world_model(cfg, OneHot(6), slot_encoder=pool)
    assert wm.slot_encoder is pool and wm.transition.slot_encoder is pool
    out = COMPASLoss(wm)(make_batch(cfg))
    (out["loss_current_tokens"] + out["loss_next_tokens"]).backward()
    assert pool.module.embedding.weight.grad.abs().sum() > 0
    td = make_batch(cfg)
    tokens, slots = wm.encode_pixels(td["pixels"])
    assert torch.allclose(slots, pool.module(tokens))
    wm(TensorDict(slots=slots, action=td["action"], batch_size=[4]))
    with pytest.raises(ValueError, match=r"slot_encoder must read \['tokens'\] and write \['slots'\]"):
        make_compas_world_model(
            cfg, OneHot(6), slot_encoder=TensorDictModule(nn.Identity(), in_keys=["z"], out_keys=["slots"])
        )


def test_rename_keys_end_to_end(cfg):
    keys = COMPASKeys(pixels=("obs", "rgb"), action="act", tokens="z", slots=("latent", "slots"),
                      slot_attention="masks", reward="r")  # fmt: skip
    wm = make_compas_world_model(cfg, OneHot(6), keys=keys)
    assert wm.keys is keys
    batch = make_batch(cfg)
    td = TensorDict(
        {("obs", "rgb"): batch["pixels"], "act": batch["action"], ("next", "obs", "rgb"): batch["next", "pixels"]},
        batch_size=[4],
    )
    out = COMPASLoss(wm)(td)
    assert torch.isfinite(out["loss_next_tokens"])
    wm.encode(td)
    assert td["z"].shape == (4, 16) and td["latent", "slots"].shape == (4, 3, 16) and "masks" in td.keys()
    wm(td)
    assert td["next", "z"].shape == (4, 16)
    assert td["next", "latent", "slots"].shape == (4, 3, 16)
    assert td["next", "r"].shape == (4, 1)
    assert wm.rollout(td.select(("obs", "rgb")), torch.eye(6)[:2].expand(4, 2, 6))["latent", "slots"].shape == (
        4,
        2,
        3,
        16,
    )


def test_action_specs(cfg, continuous_spec):
    assert make_compas_world_model(cfg, OneHot(6)).discrete
    wm = make_compas_world_model(cfg, continuous_spec)
    assert wm.action_size == 9 and not wm.discrete
    with pytest.raises(
        ValueError, match=r"COMPAS takes one-hot actions \[\*, A\]; got a Categorical action spec with n=6.*OneHot\(6\)"
    ):
        make_compas_world_model(cfg, Categorical(6))
    with pytest.raises(ValueError, match="cfg must be a COMPASConfig"):
        make_compas_world_model({"tokenizer": {}}, OneHot(6))


def test_tokenizer_tau(world_model):
    tok = world_model.tokenizer
    tok.set_tau(0.3)
    assert float(tok.tau) == pytest.approx(0.3)
    assert "tau" in dict(tok.named_buffers())
    with pytest.raises(ValueError, match="Gumbel temperature must be > 0; got tau=0"):
        tok.set_tau(0)


def test_paper_presets_build(cfg):
    for preset, size, n in ((COMPASConfig.paper_pong(), 64, 256), (COMPASConfig.paper_trifinger(), 96, 576)):
        wm = make_compas_world_model(preset, 9)
        tokens, slots = wm.encode_pixels(torch.zeros(1, 3, size, size, dtype=torch.uint8))
        assert tokens.shape == (1, n) and slots.shape == (1, preset.slots.num_slots, 64)


def test_switching_between_token_and_slot_dynamics():

    cfg = COMPASConfig.tiny()
    cfg.dynamics = DynamicsConfig(kind="slots", layers=1, heads=2, width=16)
    wm = make_compas_world_model(cfg, OneHot(6))
    assert isinstance(wm.transition, SlotSpaceTransition) and isinstance(wm.token_transition, COMPASTransition)
    assert wm.dynamics == "slots" and not wm.predicts_tokens
    td = TensorDict(slots=torch.randn(2, 3, 16), action=torch.eye(6)[:2], batch_size=[2])
    assert "tokens" not in wm(td.copy())["next"].keys()
    keys, out_keys = set(wm.state_dict()), list(wm.out_keys)
    tokens = wm.with_dynamics("tokens")
    assert tokens.transition is wm.token_transition and tokens.slot_dynamics is wm.slot_dynamics
    assert tokens(td.copy())["next", "tokens"].shape == (2, 16)
    assert tokens.dynamics == "tokens" and ("next", "tokens") in tokens.out_keys
    # the original is untouched, and both share every parameter
    assert wm.transition is wm.slot_dynamics and set(wm.state_dict()) == keys and list(wm.out_keys) == out_keys
    assert {id(p) for p in tokens.parameters()} == {id(p) for p in wm.parameters()}
    assert tokens.with_dynamics("tokens") is tokens and tokens.with_dynamics("slots").transition is wm.slot_dynamics
    plain = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    with pytest.raises(ValueError, match="no slot-space dynamics head"):
        plain.with_dynamics("slots")


def test_out_keys_follow_the_dynamics_a_model_is_built_with():
    """A model is built once for its dynamics: its out_keys name what a step writes (before,
    set_dynamics("tokens") assigned into the built sequential and left ("next", "tokens") out)."""

    cfg = COMPASConfig.tiny()
    cfg.dynamics = DynamicsConfig(kind="slots", layers=1, heads=2, width=16)
    slots_model = make_compas_world_model(cfg, OneHot(6))
    tokens_model = slots_model.with_dynamics("tokens")
    td = TensorDict(slots=torch.randn(2, 3, 16), action=torch.eye(6)[:2], batch_size=[2])
    for wm in (slots_model, tokens_model, make_compas_world_model(COMPASConfig.tiny(), OneHot(6))):
        written = {
            k
            for k in wm(td.copy()).keys(include_nested=True, leaves_only=True)
            if k not in td.keys(include_nested=True)
        }
        assert set(wm.out_keys) == written, wm.dynamics


def test_world_models_implement_the_protocol():

    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    cswm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
    assert isinstance(wm, SlotWorldModel) and isinstance(cswm, SlotWorldModel)
    assert (wm.has_decoder, wm.has_slot_masks, wm.predicts_tokens) == (True, True, True)
    assert (cswm.has_decoder, cswm.has_slot_masks, cswm.predicts_tokens) == (False, True, False)
    assert not make_cswm_world_model(CSWMConfig.tiny(), OneHot(20), maps=False).has_slot_masks
    with pytest.raises(ValueError, match="C-SWM has no decoder"):
        cswm.decode(torch.zeros(1, 25, dtype=torch.long))
    with pytest.raises(ValueError, match="keys must be a COMPASKeys"):
        make_compas_world_model(COMPASConfig.tiny(), OneHot(6), keys={"pixels": "obs"})


def test_appearance_keys_learn_from_training_batches_only():
    """The loss shows each training batch's patches to the slot encoder (a token's first batch
    sets its key to the mean colour of its patches: the batch's patches are flat colours), and
    leaves the keys alone in eval mode."""
    base = COMPASConfig.tiny()
    cfg = replace(base, slots=replace(base.slots, num_slots=3, init="farthest", fixed_keys=True, appearance_keys=True))
    wm = make_compas_world_model(cfg, OneHot(6))
    encoder, loss = wm.slot_encoder.encoder, COMPASLoss(wm)
    td = make_batch(cfg)
    wm.eval()
    loss(td)
    assert not encoder.key_seen.any()
    wm.train()
    loss(td)["loss_next_tokens"].backward()
    tokens = wm.tokenizer.encode(td["pixels"]).reshape(-1)  # [B * N]; frames are flat 4x4 patches
    colours = td["pixels"][..., ::4, ::4].float().div(255).permute(0, 2, 3, 1).reshape(-1, 3)  # [B * N, 3]
    for v in tokens.unique()[:3]:
        mean = colours[tokens == v].mean(0)  # [3]
        assert torch.allclose(encoder.key_codes[v].view(3, 16), mean.unsqueeze(1).expand(3, 16), atol=1e-5)
    assert encoder.key_seen.sum() == tokens.unique().numel()
    assert encoder.slot_attention.to_v.weight.grad.abs().sum() > 0  # the slots' content trains
