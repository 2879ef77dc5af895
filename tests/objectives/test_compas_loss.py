from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F
from torchrl.data import OneHot

from tests.conftest import make_batch, sharpen
from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.config import DynamicsConfig
from torchrl_compas.foreground import foreground_pixels


def _grads(loss, params):
    grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
    return [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads, strict=True)]


def test_output_keys(world_model, cfg):
    out = COMPASLoss(world_model)(make_batch(cfg))
    assert set(out.keys()) == set(COMPASLoss(world_model).out_keys)
    for key in out.keys():
        assert out[key].shape == () and torch.isfinite(out[key])
        if not key.startswith("loss_"):
            assert not out[key].requires_grad, key


def test_gradient_isolation(world_model, cfg):
    loss_fn = COMPASLoss(world_model)
    out = loss_fn(make_batch(cfg))
    dvae = list(world_model.tokenizer.parameters())
    slot = list(world_model.slot_encoder.parameters())
    trans = list(world_model.transformer.parameters())
    rec = out["loss_reconstruction"]
    assert all(g.abs().sum() > 0 for g in _grads(rec, dvae))
    assert all(g.abs().sum() == 0 for g in _grads(rec, slot + trans))
    for key in ("loss_current_tokens", "loss_next_tokens"):
        assert all(g.abs().sum() == 0 for g in _grads(out[key], dvae)), key
        assert sum(g.abs().sum() for g in _grads(out[key], slot)) > 0, key
        assert sum(g.abs().sum() for g in _grads(out[key], trans)) > 0, key
    tokens_loss = out["loss_current_tokens"] + out["loss_next_tokens"]
    named = list(world_model.slot_encoder.named_parameters()) + list(world_model.transformer.named_parameters())
    for (name, _), g in zip(named, _grads(tokens_loss, slot + trans), strict=True):
        assert g.abs().sum() > 0, name
    # the no-op token trains only through L_t, the action projection only through L_t+1
    net = world_model.transformer.transformer
    assert _grads(out["loss_next_tokens"], [net.noop_embedding])[0].abs().sum() == 0
    assert _grads(out["loss_current_tokens"], [net.action_proj[0].weight])[0].abs().sum() == 0


def test_weights_and_sum_formula(world_model, cfg):
    td = make_batch(cfg)
    torch.manual_seed(1)
    out = COMPASLoss(world_model)(td)
    assert torch.allclose(out["loss_reconstruction"], out["reconstruction_mse"])
    assert torch.allclose(out["loss_current_tokens"], 0.2 * out["ce_current_tokens"])
    assert torch.allclose(out["loss_next_tokens"], 0.8 * out["ce_next_tokens"])
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    expected = out["reconstruction_mse"] + 0.2 * out["ce_current_tokens"] + 0.8 * out["ce_next_tokens"]
    assert torch.allclose(total, expected)

    torch.manual_seed(1)
    custom = COMPASLoss(world_model, reconstruction_coef=0.5, current_tokens_coef=0.0, next_tokens_coef=2.0)(td)
    assert custom["loss_current_tokens"] == 0
    assert torch.allclose(custom["loss_reconstruction"], 0.5 * out["reconstruction_mse"])
    assert torch.allclose(custom["loss_next_tokens"], 2.0 * out["ce_next_tokens"])
    assert torch.allclose(custom["ce_current_tokens"], out["ce_current_tokens"])


def test_coefficients_are_buffers(world_model):
    loss_fn = COMPASLoss(world_model, next_tokens_coef=0.7)
    buffers = dict(loss_fn.named_buffers())
    assert float(buffers["next_tokens_coef"]) == pytest.approx(0.7)
    with pytest.raises(ValueError, match="current_tokens_coef must be a finite number >= 0; got -1"):
        COMPASLoss(world_model, current_tokens_coef=-1)


def test_coefficients_can_be_scheduled_by_assignment(world_model, cfg):
    """TorchRL's schedulable buffers: a float assigned to a coefficient updates the buffer in
    place (before, ``loss.next_tokens_coef = 0.5`` raised TypeError)."""
    loss_fn = COMPASLoss(world_model)
    buffer = loss_fn.next_tokens_coef
    loss_fn.next_tokens_coef = 0.5
    assert loss_fn.next_tokens_coef is buffer and float(buffer) == 0.5
    assert set(COMPASLoss.COEFFICIENTS) <= set(dict(loss_fn.named_buffers()))
    world_model.eval()
    out = loss_fn(make_batch(cfg))
    torch.testing.assert_close(out["loss_next_tokens"], 0.5 * out["ce_next_tokens"])


def test_next_frame_term_uses_the_slots_of_frame_t(world_model, cfg):
    """Known answer: L_t+1 equals the cross-entropy of tokens_t+1 given slots_t (not slots_t+1)."""
    world_model.eval()  # hard dVAE codes: no Gumbel noise
    sharpen(world_model)
    td = make_batch(cfg)
    enc = world_model.slot_encoder
    enc.generator = torch.Generator().manual_seed(5)
    out = COMPASLoss(world_model)(td)

    tokens = world_model.tokenizer.encode(td["pixels"])
    next_tokens = world_model.tokenizer.encode(td["next", "pixels"])
    assert not torch.equal(tokens, next_tokens)

    def ce(slots, action, target):
        logits = world_model.transformer.logits(slots, action, target)
        return F.cross_entropy(logits.flatten(0, -2), target.flatten())

    slots_t = enc.encode(tokens, generator=torch.Generator().manual_seed(5))[0]
    slots_next = enc.encode(next_tokens, generator=torch.Generator().manual_seed(5))[0]
    expected = ce(slots_t, td["action"], next_tokens)
    assert torch.allclose(out["ce_next_tokens"], expected, atol=1e-5)
    assert not torch.allclose(out["ce_next_tokens"], ce(slots_next, td["action"], next_tokens), atol=1e-4)
    assert torch.allclose(out["ce_current_tokens"], ce(slots_t, None, tokens), atol=1e-5)


def test_reconstruction_known_answer_in_eval_mode(world_model, cfg):
    world_model.eval()
    td = make_batch(cfg)
    out = COMPASLoss(world_model)(td)
    dvae = world_model.tokenizer.dvae
    tokens = world_model.tokenizer.encode(td["pixels"])
    recon = dvae.decode(dvae.codes_from_tokens(tokens))
    assert torch.allclose(out["reconstruction_mse"], F.mse_loss(recon, td["pixels"].float() / 255), atol=1e-6)


def test_set_keys(world_model, cfg):
    loss_fn = COMPASLoss(world_model)
    with pytest.raises(ValueError, match="pixelz is not an accepted tensordict key"):
        loss_fn.set_keys(pixelz="frame")
    # the tokens and slots are the world model's keys (before, set_keys(tokens="z") raised KeyError)
    with pytest.raises(ValueError, match=r"the world model's .*keys=COMPASKeys\(tokens=...\)"):
        loss_fn.set_keys(tokens="z")
    loss_fn.set_keys(pixels="frame", action="act")
    assert loss_fn.in_keys == ["frame", "act", ("next", "frame")]
    td = make_batch(cfg)
    td.rename_key_("pixels", "frame")
    td.rename_key_(("next", "pixels"), ("next", "frame"))
    td.rename_key_("action", "act")
    out = loss_fn(td)
    assert torch.isfinite(out["loss_next_tokens"])


@pytest.mark.parametrize("batch_shape", [(), (3,), (2, 3)])
def test_leading_dims(world_model, cfg, batch_shape):
    out = COMPASLoss(world_model)(make_batch(cfg, batch_shape))
    assert all(torch.isfinite(v) for v in out.values())


def test_continuous_actions(cfg, continuous_spec):
    wm = make_compas_world_model(cfg, continuous_spec)
    assert not wm.discrete and wm.action_size == 9
    out = COMPASLoss(wm)(make_batch(cfg, action_size=9, discrete=False))
    out["loss_next_tokens"].backward()
    assert wm.transformer.transformer.action_proj[0].weight.grad.abs().sum() > 0


def test_tiny_model_overfits_one_batch():
    torch.manual_seed(0)
    cfg = COMPASConfig.tiny()
    wm = make_compas_world_model(cfg, OneHot(6))
    loss_fn = COMPASLoss(wm)
    opt = torch.optim.Adam(loss_fn.parameters(), lr=2e-3)
    td = make_batch(cfg, (4,))
    totals = []
    for _ in range(300):
        out = loss_fn(td)
        loss = out["loss_reconstruction"] + out["loss_current_tokens"] + out["loss_next_tokens"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        totals.append(loss.item())
    first, last = sum(totals[:5]) / 5, sum(totals[-5:]) / 5
    assert last < 0.5 * first, (first, last)


def _heads_model(kind="slots"):

    cfg = COMPASConfig.tiny()
    cfg.dynamics = DynamicsConfig(kind=kind, layers=1, heads=2, width=16)
    return make_compas_world_model(cfg, OneHot(6))


def _grad_sum(module):
    return sum(p.grad.abs().sum().item() for p in module.parameters() if p.grad is not None)


def test_reward_and_slot_dynamics_terms_train_only_their_heads():
    torch.manual_seed(0)
    wm = _heads_model()
    loss_fn = COMPASLoss(wm, reward_coef=0.5)
    td = make_batch(wm.config, (4,))
    td.set(("next", "reward"), torch.randn(4, 1))
    out = loss_fn(td)
    assert {"loss_reward", "loss_slot_dynamics"} <= set(out.keys()) and set(loss_fn.out_keys) >= {"loss_reward"}
    out["loss_reward"].backward()
    assert _grad_sum(wm.reward_model) > 0
    assert _grad_sum(wm.slot_encoder) == 0 and _grad_sum(wm.tokenizer) == 0 and _grad_sum(wm.transformer) == 0
    wm.zero_grad(set_to_none=True)
    loss_fn(td)["loss_slot_dynamics"].backward()
    assert _grad_sum(wm.slot_dynamics) > 0
    assert _grad_sum(wm.slot_encoder) == 0 and _grad_sum(wm.reward_model) == 0 and _grad_sum(wm.transformer) == 0


def test_reward_term_is_the_weighted_mse_and_reads_the_reward_only_when_on():
    torch.manual_seed(0)
    wm = _heads_model("tokens")
    td = make_batch(wm.config, (4,))
    assert "loss_reward" not in COMPASLoss(wm)(td).keys()  # no reward in td, and none needed
    assert wm.slot_dynamics is None and "loss_slot_dynamics" not in COMPASLoss(wm)(td).keys()
    with pytest.raises(KeyError, match="reward"):
        COMPASLoss(wm, reward_coef=1.0)(td)
    target = torch.randn(4, 1)
    td.set(("next", "reward"), target)
    torch.manual_seed(3)
    a = COMPASLoss(wm, reward_coef=1.0)(td)["loss_reward"]
    torch.manual_seed(3)
    b = COMPASLoss(wm, reward_coef=2.0)(td)["loss_reward"]
    torch.testing.assert_close(b, 2 * a, rtol=1e-4, atol=1e-6)
    td.set(("next", "reward"), target + 10.0)
    assert COMPASLoss(wm, reward_coef=1.0)(td)["loss_reward"] > a + 50
    td.set(("next", "reward"), torch.tensor([[0.0], [float("nan")], [1.0], [float("inf")]]))
    with pytest.raises(ValueError, match=r"holds NaN or inf rewards \(2 of 4\)"):
        COMPASLoss(wm, reward_coef=1.0)(td)


def test_slot_dynamics_head_learns_a_batch_and_steps_the_world_model():
    torch.manual_seed(0)
    wm = _heads_model()
    loss_fn = COMPASLoss(wm)
    td = make_batch(wm.config, (8,))
    optim = torch.optim.Adam(wm.slot_dynamics.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss = loss_fn(td)["loss_slot_dynamics"]
        first = first if first is not None else loss.item()
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert loss.item() < 0.5 * first
    # the world model steps with the head: no tokens, and rollout uses it
    out = wm.rollout(td.select("pixels"), torch.eye(6)[:2].expand(8, 2, 6))
    assert "tokens" not in out.keys() and out["slots"].shape == (8, 2, 3, 16)
    with pytest.raises(ValueError, match="steps in slot space"):
        wm.rollout(td.select("pixels"), torch.eye(6)[:2].expand(8, 2, 6), decode=True)


def test_codebook_term_known_answers_and_dvae_only_gradient(cfg):
    """log V - H(mean usage): 0 for uniform usage; the term reaches the dVAE only."""
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6))
    loss_fn = COMPASLoss(wm, codebook_coef=0.5)
    td = make_batch(cfg)
    out = loss_fn(td)
    assert "loss_codebook" in out.keys() and "loss_codebook" in loss_fn.out_keys
    dvae = wm.tokenizer.dvae
    with torch.no_grad():  # a constant encoder output: every token equally likely everywhere
        dvae.encoder[-1].weight.zero_()
        dvae.encoder[-1].bias.zero_()
    assert loss_fn(td)["loss_codebook"].item() == pytest.approx(0.0, abs=1e-6)
    with torch.no_grad():  # every patch certain of token 0: usage one-hot, the term is 0.5 log V
        dvae.encoder[-1].bias[0] = 100.0
    term = loss_fn(td)["loss_codebook"]
    assert term.item() == pytest.approx(0.5 * math.log(cfg.tokenizer.vocab_size), rel=1e-4)
    with torch.no_grad():
        dvae.encoder[-1].bias[0] = 1.0
    term = loss_fn(td)["loss_codebook"]
    rest = [p for n, p in wm.named_parameters() if not n.startswith("module.0")]
    tok = list(wm.tokenizer.parameters())
    assert any(g.abs().sum() > 0 for g in _grads(term, tok))
    assert all(g.abs().sum() == 0 for g in _grads(term, [p for p in rest if all(p is not q for q in tok)]))
    assert "loss_codebook" not in COMPASLoss(wm).out_keys  # off by default (the paper)


def test_tokenizer_losses_are_the_dvae_terms_of_the_full_loss(world_model, cfg):
    loss_fn = COMPASLoss(world_model, codebook_coef=0.1).eval()
    td = make_batch(cfg)
    alone, full = loss_fn.tokenizer_losses(td), loss_fn(td)
    assert set(alone.keys()) == {"loss_reconstruction", "loss_codebook", "reconstruction_mse", "tau"}
    for key in alone.keys():
        assert torch.allclose(alone[key], full[key]), key


def test_changed_tokens_weight_is_a_weighted_mean_over_the_changed_tokens(cfg):
    cfg.slots = replace(cfg.slots, init="learned")  # no slot noise: every pass sees the same slots
    world_model = make_compas_world_model(cfg, OneHot(6)).eval()  # hard codes, no Gumbel noise
    td = make_batch(cfg)
    plain = COMPASLoss(world_model)(td)
    heavy = COMPASLoss(world_model, changed_tokens_weight=5.0)(td)
    # recompute by hand from the same teacher-forced logits
    tokens = world_model.tokenizer.encode(td["pixels"])
    next_tokens = world_model.tokenizer.encode(td["next", "pixels"])
    slots = world_model.encode(td.select("pixels").clone())["slots"]
    _, logits = world_model.transformer.paired_logits(slots, td["action"], tokens, next_tokens)
    ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]).float(), next_tokens.reshape(-1), reduction="none")
    changed = (next_tokens != tokens).reshape(-1).float()
    assert 0 < changed.mean() < 1  # the batch has both kinds
    assert torch.allclose(plain["ce_next_tokens"], ce.mean(), atol=1e-5)
    w = 1 + 4 * changed
    assert torch.allclose(heavy["ce_next_tokens"], (w * ce).sum() / w.sum(), atol=1e-5)
    assert torch.allclose(heavy["loss_next_tokens"], 0.8 * heavy["ce_next_tokens"])
    with pytest.raises(ValueError, match="changed_tokens_weight must be a finite number >= 0"):
        COMPASLoss(world_model, changed_tokens_weight=float("nan"))


def test_rare_tokens_power_weighs_each_token_by_its_codes_batch_share(cfg):
    cfg.slots = replace(cfg.slots, init="learned")  # no slot noise: every pass sees the same slots
    world_model = make_compas_world_model(cfg, OneHot(6)).eval()
    td = make_batch(cfg)
    plain = COMPASLoss(world_model)(td)
    rare = COMPASLoss(world_model, rare_tokens_power=0.5)(td)
    both = COMPASLoss(world_model, rare_tokens_power=0.5, changed_tokens_weight=3.0)(td)
    tokens = world_model.tokenizer.encode(td["pixels"])
    next_tokens = world_model.tokenizer.encode(td["next", "pixels"])
    slots = world_model.encode(td.select("pixels").clone())["slots"]
    logits_t, logits_next = world_model.transformer.paired_logits(slots, td["action"], tokens, next_tokens)
    v = logits_t.shape[-1]
    ce_t = F.cross_entropy(logits_t.reshape(-1, v).float(), tokens.reshape(-1), reduction="none")
    ce_n = F.cross_entropy(logits_next.reshape(-1, v).float(), next_tokens.reshape(-1), reduction="none")
    # each code's share of the 2 * B * N target tokens, by counting
    pool = torch.cat([tokens.reshape(-1), next_tokens.reshape(-1)]).tolist()
    share = {c: pool.count(c) / len(pool) for c in set(pool)}
    assert len(share) > 1 and len(set(share.values())) > 1  # codes of unequal shares: the weights differ
    w_t = torch.tensor([share[c] ** -0.5 for c in tokens.reshape(-1).tolist()])
    w_n = torch.tensor([share[c] ** -0.5 for c in next_tokens.reshape(-1).tolist()])
    assert torch.allclose(rare["ce_current_tokens"], (w_t * ce_t).sum() / w_t.sum(), atol=1e-5)
    assert torch.allclose(rare["ce_next_tokens"], (w_n * ce_n).sum() / w_n.sum(), atol=1e-5)
    assert not torch.allclose(rare["ce_next_tokens"], plain["ce_next_tokens"])
    w_both = w_n * (1 + 2 * (next_tokens != tokens).reshape(-1).float())  # the two weights multiply
    assert torch.allclose(both["ce_next_tokens"], (w_both * ce_n).sum() / w_both.sum(), atol=1e-5)
    assert torch.allclose(both["ce_current_tokens"], rare["ce_current_tokens"])  # L_t has no changed weight
    with pytest.raises(ValueError, match="rare_tokens_power must be a finite number >= 0"):
        COMPASLoss(world_model, rare_tokens_power=-1.0)


def test_slot_decoder_term_trains_the_slot_encoder_only(cfg):

    torch.manual_seed(0)
    with_decoder = dataclasses.replace(cfg, slots=dataclasses.replace(cfg.slots, mixture_decoder=True))
    wm = make_compas_world_model(with_decoder, OneHot(6))
    loss_fn = COMPASLoss(wm, slot_decoder_coef=0.5)
    td = make_batch(with_decoder)
    out = loss_fn(td)
    assert "loss_slot_decoder" in loss_fn.out_keys
    assert out["loss_slot_decoder"].item() == pytest.approx(0.5 * out["ce_slot_decoder"].item())
    encoder = list(wm.slot_encoder.parameters())
    others = [p for p in wm.parameters() if all(p is not q for q in encoder)]
    assert any(g.abs().sum() > 0 for g in _grads(out["loss_slot_decoder"], encoder))
    assert all(g.abs().sum() == 0 for g in _grads(out["loss_slot_decoder"], others))
    assert "loss_slot_decoder" not in COMPASLoss(wm).out_keys  # off by default (the paper)
    with pytest.raises(ValueError, match="mixture_decoder=True"):
        COMPASLoss(make_compas_world_model(cfg, OneHot(6)), slot_decoder_coef=1.0)


def test_a_detached_slot_decoder_trains_itself_and_not_the_slots(cfg):

    torch.manual_seed(0)
    with_decoder = dataclasses.replace(cfg, slots=dataclasses.replace(cfg.slots, mixture_decoder=True))
    wm = make_compas_world_model(with_decoder, OneHot(6))
    loss_fn = COMPASLoss(wm, slot_decoder_coef=1.0)
    loss_fn.slot_decoder_detached = True
    term = loss_fn(make_batch(with_decoder))["loss_slot_decoder"]
    decoder = list(wm.slot_encoder.encoder.mixture_decoder.parameters())
    rest = [p for p in wm.slot_encoder.parameters() if all(p is not q for q in decoder)]
    assert all(g.abs().sum() > 0 for g in _grads(term, decoder))
    assert all(g.abs().sum() == 0 for g in _grads(term, rest))


def test_reward_term_with_slots_that_start_from_the_frame():
    """With the farthest init the encoder cannot start frame t+1 from frame t's slots; the reward
    term encodes frame t+1 on its own, and its gradient reaches the reward head only."""
    base = COMPASConfig.tiny()
    cfg = replace(base, slots=replace(base.slots, num_slots=3, init="farthest", fixed_keys=True, key_position=0.0))
    wm = make_compas_world_model(cfg, OneHot(6))
    assert not wm.slot_encoder.takes_initial_slots
    td = make_batch(cfg, (4,))
    td.set(("next", "reward"), torch.randn(4, 1))
    out = COMPASLoss(wm, reward_coef=1.0)(td)
    out["loss_reward"].backward()
    head = [p.grad for p in wm.reward_model.parameters()]
    assert all(g is not None for g in head) and sum(g.abs().sum() for g in head) > 0
    assert all(p.grad is None for p in wm.slot_encoder.parameters())


def test_foreground_weight_is_the_weighted_squared_error(world_model, cfg):
    world_model.eval()  # hard codes: the reconstruction is deterministic
    td = make_batch(cfg, (3,))
    recon, _, target = world_model.tokenizer.reconstruct(td["pixels"])
    error = (recon - target).pow(2)
    plain = COMPASLoss(world_model)(td)
    weighted = COMPASLoss(world_model, foreground_weight=20.0)(td)
    fg = foreground_pixels(td["pixels"]).unsqueeze(1).float()  # [B, 1, H, W]
    expected = (error * (1 + 19 * fg)).mean()
    torch.testing.assert_close(weighted["loss_reconstruction"], expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(plain["loss_reconstruction"], error.mean(), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(
        weighted["reconstruction_mse"], plain["reconstruction_mse"]
    )  # the diagnostic stays plain
    assert weighted["loss_reconstruction"] > plain["loss_reconstruction"]
