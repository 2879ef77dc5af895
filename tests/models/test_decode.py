"""The decode engine (``models/decode.py``) against its contract: the uncached reference path of
``ActionSlotTransformer.generate``, token for token, and every parameter of ``Block`` read."""

from __future__ import annotations

import shutil
import sysconfig
from pathlib import Path

import pytest
import torch

from tests.models import nets
from torchrl_compas.models import ActionSlotTransformer
from torchrl_compas.models.decode import DecodeLayer, KVCache, decode_position
from torchrl_compas.models.transformer import Block

CFG = nets.CFG


def test_cached_greedy_equals_uncached():
    net = nets.net()
    mem = nets.memory(net, b=4)
    cached, logits_c = net.generate(mem, use_cache=True, return_logits=True)
    uncached, logits_u = net.generate(mem, use_cache=False, return_logits=True)
    assert torch.equal(cached, uncached)
    assert torch.allclose(logits_c, logits_u, atol=1e-5)
    # generated logits are the teacher-forced logits of the generated sequence
    assert torch.allclose(net(mem, cached), logits_c, atol=1e-5)
    assert torch.equal(net(mem, cached).argmax(-1), cached)


def test_cached_sampling_equals_uncached_with_the_same_generator():
    net = nets.net()
    mem = nets.memory(net, b=4)
    a = net.generate(mem, greedy=False, generator=torch.Generator().manual_seed(7))
    b = net.generate(mem, greedy=False, generator=torch.Generator().manual_seed(7), use_cache=False)
    c = net.generate(mem, greedy=False, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


_HAS_CXX = (shutil.which("g++") or shutil.which("c++")) is not None and (
    Path(sysconfig.get_paths()["include"]) / "Python.h"
).exists()


@pytest.mark.skipif(not _HAS_CXX, reason="Inductor's C++ wrapper needs a C++ compiler and the Python headers")
@pytest.mark.slow
def test_compiled_decode_step_equals_eager_cache():
    net = nets.net()
    mem = nets.memory(net, b=4)
    tokens, logits = net.generate(mem, return_logits=True)
    tokens_c, logits_c = net.generate(mem, compile=True, return_logits=True)
    assert torch.equal(tokens_c, tokens)
    torch.testing.assert_close(logits_c, logits, atol=1e-5, rtol=1e-5)
    # one graph serves other batch sizes and sampling (picked outside the graph)
    g = [torch.Generator().manual_seed(3) for _ in range(2)]
    a = net.generate(mem[:3], greedy=False, generator=g[0], compile=True)
    assert torch.equal(a, net.generate(mem[:3], greedy=False, generator=g[1]))


def test_cache_under_bf16_autocast_matches_the_reference_logits():
    """Under bf16 the two paths round differently, so a near tie may pick another token and the
    sequences part; the contract is that each cached step's logits are the reference
    (teacher-forced) logits of the cached prefix, within bf16 rounding. Before, this test
    asserted only the shape and dtype."""
    net = nets.net()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        for b in (4, 64):
            mem = net.memory(torch.randn(b, 3, 16), torch.eye(6)[torch.arange(b) % 6])
            cached, logits_c = net.generate(mem, return_logits=True)
            reference = net(mem, cached)
            assert cached.dtype == torch.int64 and logits_c.dtype == reference.dtype
            torch.testing.assert_close(logits_c.float(), reference.float(), atol=0.05, rtol=0)
            wrong = net(mem, (cached + 1) % 32)  # a prefix the cache did not decode
            assert (wrong.float() - logits_c.float()).abs().max() > 0.05


def test_the_decode_layer_reads_every_submodule_of_the_block():
    """A submodule added to Block must be added to the decode engine: the layout names the
    block's submodules it reads, and every parameter of a block reaches the cached output."""
    block = Block(CFG)
    assert set(dict(block.named_children())) == DecodeLayer.SOURCES
    torch.manual_seed(0)
    with torch.no_grad():
        for p in block.parameters():
            p.add_(torch.randn_like(p) * 0.1)  # non-zero biases: every term moves the output
    memory = torch.randn(3, 4, CFG.width)
    cache = KVCache(2)
    x0, x1 = torch.randn(3, CFG.width), torch.randn(3, CFG.width)
    layer = DecodeLayer.from_block(block, memory)
    decode_position(x0, 0, cache, layer)
    decode_position(x1, 1, cache, layer).pow(2).sum().backward()  # position 1 reads position 0's keys
    unused = [name for name, p in block.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not unused, f"parameters of Block that the cached path never reads: {unused}"
    # and the two positions are Block.forward's, position by position
    kv = block.cross_attn.memory_kv(memory)
    with torch.no_grad():
        expected = block(torch.stack([x0, x1], 1), kv)
        cache = KVCache(2)
        got = torch.stack([decode_position(x, i, cache, layer) for i, x in enumerate((x0, x1))], 1)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)


def test_checkpoints_from_before_the_named_mlp_still_load():
    """The MLP was an nn.Sequential (mlp.0 / mlp.2): old state dicts load into fc_in / fc_out."""
    net = nets.net()
    old = {k.replace("mlp.fc_in.", "mlp.0.").replace("mlp.fc_out.", "mlp.2."): v for k, v in net.state_dict().items()}
    assert "blocks.0.mlp.0.weight" in old
    fresh = ActionSlotTransformer(CFG, 32, 16, 16, 6)
    fresh.load_state_dict(old)
    torch.testing.assert_close(fresh.blocks[0].mlp.fc_out.weight, net.blocks[0].mlp.fc_out.weight)
