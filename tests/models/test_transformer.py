from __future__ import annotations

import pytest
import torch

from tests.models import nets
from torchrl_compas import TransformerConfig
from torchrl_compas.models import ActionSlotTransformer
from torchrl_compas.models.attention import attention


def test_logits_shape():
    net = nets.net()
    mem = nets.memory(net)
    assert mem.shape == (3, 4, 32)
    assert net(mem, torch.randint(0, 32, (3, 16))).shape == (3, 16, 32)


@pytest.mark.parametrize("j", [0, 5, 15])
def test_causal_mask(j):
    """Changing token j changes no logit at positions <= j (position i sees tokens < i)."""
    net = nets.net()
    mem = nets.memory(net)
    tokens = torch.randint(0, 32, (3, 16))
    other = tokens.clone()
    other[:, j] = (other[:, j] + 1) % 32
    a, b = net(mem, tokens), net(mem, other)
    assert torch.allclose(a[:, : j + 1], b[:, : j + 1], atol=1e-6)
    if j < 15:
        assert not torch.allclose(a[:, j + 1 :], b[:, j + 1 :], atol=1e-4)


def test_logits_depend_on_slots_and_action():
    net = nets.net()
    slots = torch.randn(2, 3, 16)
    tokens = torch.randint(0, 32, (2, 16))
    base = net(net.memory(slots, torch.eye(6)[:2]), tokens)
    assert not torch.allclose(base, net(net.memory(slots, torch.eye(6)[2:4]), tokens), atol=1e-4)
    assert not torch.allclose(base, net(net.memory(slots + 1, torch.eye(6)[:2]), tokens), atol=1e-4)


def test_noop_is_its_own_embedding_not_a_zero_action():
    net = nets.net()
    slots = torch.randn(2, 3, 16)
    noop = net.memory(slots, None)[:, -1]
    zero = net.memory(slots, torch.zeros(2, 6))[:, -1]
    assert torch.equal(net.action_token(None, 2), net.noop_embedding.expand(2, -1))
    assert torch.allclose(noop, net.memory_norm(net.noop_embedding).expand(2, -1))  # per entry LayerNorm
    assert not torch.allclose(noop, zero)
    assert net.noop_embedding.requires_grad


def test_bad_temperature():
    net = nets.net()
    with pytest.raises(ValueError, match="temperature must be > 0 for sampling; got 0.0"):
        net.generate(nets.memory(net), greedy=False, temperature=0.0)


def test_sampling_follows_the_softmax():
    net = nets.net()
    probs = torch.tensor([0.2, 0.3, 0.5])
    logits = probs.log().expand(20000, 3)
    picks = net._pick(logits, greedy=False, temperature=1.0, generator=torch.Generator().manual_seed(0))
    freq = torch.bincount(picks, minlength=3).float() / 20000
    assert torch.allclose(freq, probs, atol=0.015)
    hot = net._pick(logits, greedy=False, temperature=0.05, generator=torch.Generator().manual_seed(0))
    assert (hot == 2).float().mean() > 0.99


@pytest.mark.parametrize("causal,memory", [(False, 6), (True, 16)])
def test_low_precision_attention_matches_fp32(causal, memory):
    """Under CPU bf16 autocast, both attention routes (short-memory matmuls, upcast flash) stay
    within bf16 rounding of fp32 SDPA, in value and gradient."""
    g = torch.Generator().manual_seed(0)
    q, k, v = (torch.randn(2, 4, 16 if causal else 10, 8, generator=g) for _ in range(3))
    k, v = k[:, :, :memory], v[:, :, :memory]
    leaves = [t.clone().requires_grad_() for t in (q, k, v)]
    ref = torch.nn.functional.scaled_dot_product_attention(*leaves, is_causal=causal)
    ref_grads = torch.autograd.grad(ref.square().sum(), leaves)
    low = [t.clone().requires_grad_() for t in (q, k, v)]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = attention(*(t.bfloat16() for t in low), is_causal=causal)
    assert out.dtype == torch.bfloat16
    grads = torch.autograd.grad(out.float().square().sum(), low)
    torch.testing.assert_close(out.float(), ref, atol=3e-2, rtol=3e-2)
    for a, b in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(a, b, atol=6e-2, rtol=6e-2)


def test_memory_norm_puts_slots_and_action_at_the_decoder_scale():
    """With the GPT-2 init the raw memory is ~100x smaller than a LayerNorm'd stream; normalised,
    every memory entry (slots and the action token) has unit scale."""
    torch.manual_seed(0)
    cfg = TransformerConfig(layers=2, heads=2, width=32, mlp_ratio=2)
    on = ActionSlotTransformer(cfg, 32, 16, 16, 6)
    off = ActionSlotTransformer(
        TransformerConfig(layers=2, heads=2, width=32, mlp_ratio=2, memory_norm=False), 32, 16, 16, 6
    )
    slots, action = torch.randn(4, 3, 16), torch.eye(6)[:4]
    m_on, m_off = on.memory(slots, action), off.memory(slots, action)
    assert torch.allclose(m_on[:, :-1].std(dim=-1, unbiased=False), torch.ones(4, 3), atol=1e-2)
    assert m_off[:, -1].std() < 0.01 and m_off[:, :-1].std() < 0.2  # action token and slots far below 1
    # the raw action token's variance is below LayerNorm's eps at init, so it is not yet at unit
    # scale, but ~100x larger than without the norm
    assert m_on[:, -1].std() > 100 * m_off[:, -1].std()


def test_input_mask_hides_the_prefix_in_training_only():
    net = nets.net()
    mem = nets.memory(net)
    tokens = torch.randint(0, 32, (3, 16))
    net.cfg.input_mask = 1.0
    eval_logits = net(mem, tokens)
    other = tokens.clone()
    other[:, :-1] = (other[:, :-1] + 1) % 32  # another prefix everywhere
    assert not torch.allclose(eval_logits, net(mem, other), atol=1e-4)  # eval: the prefix matters
    net.train()
    masked = net(mem, tokens)
    assert torch.allclose(masked, net(mem, other), atol=1e-6)  # every input after BOS hidden
    net.cfg.input_mask = 0.0
    assert torch.allclose(net(mem, tokens), eval_logits, atol=1e-6)  # no dropout: train == eval


def test_input_mask_must_be_a_probability():
    with pytest.raises(ValueError, match="input_mask"):
        TransformerConfig(input_mask=1.5)


def _parallel_net() -> ActionSlotTransformer:
    net = nets.net()
    net.cfg = TransformerConfig(**{**nets.CFG.__dict__, "parallel": True})
    for block in net.blocks:
        block.self_attn.causal = False
    return net


def test_parallel_decoder_predicts_every_token_from_the_memory_alone():
    """``parallel``: the logits ignore the tokens (every input is BOS), see every position's
    stream (not causal), and generation is the argmax of those logits in one pass."""
    par = ActionSlotTransformer(TransformerConfig(layers=2, heads=2, width=32, parallel=True), 32, 16, 16, 6)
    assert all(not block.self_attn.causal for block in par.blocks)
    net = _parallel_net()
    mem = nets.memory(net)
    tokens = torch.randint(0, 32, (3, 16))
    logits = net(mem, tokens)
    assert torch.equal(logits, net(mem, (tokens + 1) % 32))  # the target tokens never enter
    generated, gen_logits = net.generate(mem, return_logits=True)
    assert torch.allclose(gen_logits, logits, atol=1e-6)
    assert torch.equal(generated, logits.argmax(-1))
    other = mem.clone()
    other[0, 0] += 1.0  # one slot of one frame changes: that frame's logits move, the others' do not
    moved = net(other, tokens)
    assert not torch.allclose(moved[0], logits[0], atol=1e-4)
    assert torch.allclose(moved[1:], logits[1:], atol=1e-6)


def test_parallel_decoder_sampling_draws_each_position():
    net = _parallel_net()
    mem = nets.memory(net, b=1).expand(4000, -1, -1)
    g = torch.Generator().manual_seed(0)
    tokens = net.generate(mem, greedy=False, generator=g)  # [4000, 16]
    probs = net(mem[:1], tokens[:1]).softmax(-1)[0]  # [16, V]
    for i in (0, 7, 15):
        freq = torch.bincount(tokens[:, i], minlength=32).float() / 4000
        assert (freq - probs[i]).abs().max() < 0.03
