"""The decode engine: cached, one-position-at-a-time generation for :class:`ActionSlotTransformer`.

:meth:`ActionSlotTransformer.generate` calls :func:`generate_cached` by default; its
``use_cache=False`` path (the whole prefix recomputed at every position with
:meth:`Block.forward`) is the reference this engine must reproduce token for token, which
``tests/models/test_decode.py`` checks.

Why a second form of the block at all: decoding one position per call, Python dispatch and module
lookups are most of the cost. So each block is laid out once per frame as a :class:`DecodeLayer` of
plain tensors (dense weights transposed for ``addmm``, ~25% faster than ``linear`` at B = 16; the
cross-attention folded into the memory, :func:`fold_cross_attention`), and
:func:`decode_position` runs the block on them.

Dimensions: B batch, M memory length, N tokens per frame, W width, H heads, hd = W / H, V vocabulary.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_compas.models.attention import attention


class KVCache:
    """Preallocated self-attention keys and values of one layer, ``[B, H, N, hd]`` each.

    Position ``i`` is written in place (no ``torch.cat`` per step, which spent 83% of generation
    time in a prototype); the buffers are allocated on the first write with the dtype of the
    keys, so that autocast works.
    """

    def __init__(self, max_len: int) -> None:
        self.max_len = max_len
        self.k: torch.Tensor | None = None
        self.v: torch.Tensor | None = None

    def allocate(self, b: int, h: int, hd: int, dtype: torch.dtype, device: torch.device) -> None:
        """Allocate the ``[B, H, N, hd]`` buffers now (a compiled step only writes into them)."""
        self.k = torch.empty(b, h, self.max_len, hd, dtype=dtype, device=device)
        self.v = torch.empty(b, h, self.max_len, hd, dtype=dtype, device=device)

    def append(self, pos: int, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Write ``k, v: [B, H, 1, hd]`` at ``pos``; return the keys and values of ``[0, pos]``."""
        if self.k is None:
            b, h, _, hd = k.shape
            self.allocate(b, h, hd, k.dtype, k.device)
        self.k[:, :, pos : pos + 1] = k
        self.v[:, :, pos : pos + 1] = v
        return self.k[:, :, : pos + 1], self.v[:, :, : pos + 1]


def fold_cross_attention(
    cross_attn: nn.Module, memory: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fold a cross-attention's (``models.transformer.CrossAttention``) query and output projections
    into the memory.

    With ``q_h = x Wq_h^T + bq_h``, the scores of head h are ``x (s Wq_h^T k_h^T) + s bq_h k_h^T``
    and the output is ``sum_h attn_h (v_h Wp_h^T) + bp``: per position that is two ``bmm`` and a
    softmax instead of two linears and an attention call.

    Returns:
        ``score_weight [B, W, H * M]``, ``score_bias [B, 1, H * M]``, ``values [B, H * M, W]``.
    """
    b, m, w = memory.shape
    h, hd = cross_attn.heads, w // cross_attn.heads
    k, v = cross_attn.memory_kv(memory)  # [B, H, M, hd]
    scale = hd**-0.5
    wq = cross_attn.q.weight.view(h, hd, w)  # [H, hd, W]
    score_weight = torch.einsum("hdw,bhmd->bwhm", wq, k).reshape(b, w, h * m) * scale
    score_bias = torch.einsum("hd,bhmd->bhm", cross_attn.q.bias.view(h, hd), k).reshape(b, 1, h * m) * scale
    wp = cross_attn.proj.weight.view(w, h, hd)  # [W, H, hd]
    values = torch.einsum("bhmd,whd->bhmw", v, wp).reshape(b, h * m, w)
    return score_weight, score_bias, values


class DecodeLayer(NamedTuple):
    """One :class:`Block`'s tensors for single-position decoding, read from its named submodules
    by :meth:`from_block` (the fields name the submodule each comes from)."""

    norm_self_w: torch.Tensor
    norm_self_b: torch.Tensor
    self_qkv_t: torch.Tensor  # self_attn.qkv, transposed [W, 3W]
    self_qkv_b: torch.Tensor
    self_proj_t: torch.Tensor  # self_attn.proj, transposed
    self_proj_b: torch.Tensor
    norm_cross_w: torch.Tensor
    norm_cross_b: torch.Tensor
    cross_score_weight: torch.Tensor  # cross_attn.q folded into the memory's keys
    cross_score_bias: torch.Tensor
    cross_values: torch.Tensor  # the memory's values folded into cross_attn.proj
    cross_proj_b: torch.Tensor
    norm_mlp_w: torch.Tensor
    norm_mlp_b: torch.Tensor
    mlp_in_t: torch.Tensor  # mlp.fc_in, transposed
    mlp_in_b: torch.Tensor
    mlp_out_t: torch.Tensor  # mlp.fc_out, transposed
    mlp_out_b: torch.Tensor
    heads: int
    eps: float

    SOURCES = frozenset({"norm_self", "self_attn", "norm_cross", "cross_attn", "norm_mlp", "mlp"})
    """The submodules of :class:`Block` this layout reads (a test compares it with the block's)."""

    @classmethod
    def from_block(cls, block: nn.Module, memory: torch.Tensor) -> DecodeLayer:
        """``block``'s (a ``models.transformer.Block``) parameters laid out for :func:`decode_position`,
        for one ``memory [B, M, W]``."""
        sa, ca, mlp = block.self_attn, block.cross_attn, block.mlp
        score_weight, score_bias, values = fold_cross_attention(ca, memory)
        return cls(
            block.norm_self.weight, block.norm_self.bias,
            sa.qkv.weight.t().contiguous(), sa.qkv.bias,
            sa.proj.weight.t().contiguous(), sa.proj.bias,
            block.norm_cross.weight, block.norm_cross.bias,
            score_weight, score_bias, values, ca.proj.bias,
            block.norm_mlp.weight, block.norm_mlp.bias,
            mlp.fc_in.weight.t().contiguous(), mlp.fc_in.bias,
            mlp.fc_out.weight.t().contiguous(), mlp.fc_out.bias,
            sa.heads, block.norm_self.eps,
        )  # fmt: skip


def decode_position(x: torch.Tensor, pos: int, cache: KVCache, p: DecodeLayer) -> torch.Tensor:
    """One block on one new position ``x: [B, W]`` at index ``pos`` -> ``[B, W]``.

    Same function as :meth:`Block.forward` at that position, with the keys/values of positions
    ``< pos`` read from ``cache`` and those of ``pos`` written into it.
    """
    b, w = x.shape
    shape = (w,)
    h = F.layer_norm(x, shape, p.norm_self_w, p.norm_self_b, p.eps)
    qkv = torch.addmm(p.self_qkv_b, h, p.self_qkv_t).view(b, 3, p.heads, 1, w // p.heads)
    k, v = cache.append(pos, qkv[:, 1], qkv[:, 2])
    y = attention(qkv[:, 0], k, v)  # [B, H, 1, hd]
    x = torch.addmm(p.self_proj_b, y.reshape(b, w), p.self_proj_t).add_(x)
    h = F.layer_norm(x, shape, p.norm_cross_w, p.norm_cross_b, p.eps)
    scores = torch.baddbmm(p.cross_score_bias, h.unsqueeze(1), p.cross_score_weight).view(b, p.heads, -1)
    attn = scores.softmax(dim=-1).view(b, 1, -1)
    x = torch.baddbmm(p.cross_proj_b, attn, p.cross_values).view(b, w).add_(x)
    h = F.layer_norm(x, shape, p.norm_mlp_w, p.norm_mlp_b, p.eps)
    h = F.gelu(torch.addmm(p.mlp_in_b, h, p.mlp_in_t))
    return torch.addmm(p.mlp_out_b, h, p.mlp_out_t).add_(x)


def decode_step(
    token: torch.Tensor,
    pos: int,
    layers: list[DecodeLayer],
    caches: list[KVCache],
    embedding: torch.Tensor,
    position: torch.Tensor,
    norm_w: torch.Tensor,
    norm_b: torch.Tensor,
    eps: float,
    head: torch.Tensor,
) -> torch.Tensor:
    """Logits ``[B, V]`` at position ``pos`` given the previous token ``token: int64 [B]``: the
    embedding, every block through :func:`decode_position`, the final norm and the head."""
    x = F.embedding(token, embedding) + position[pos]  # [B, W]
    for layer, cache in zip(layers, caches, strict=True):
        x = decode_position(x, pos, cache, layer)
    return F.linear(F.layer_norm(x, x.shape[-1:], norm_w, norm_b, eps), head)


_COMPILED_STEP = None


def compiled_decode_step():
    """:func:`decode_step` through ``torch.compile`` (dynamic shapes, Inductor's C++ wrapper).

    On CPU the per-position step is ~20 small kernels per layer, so Python dispatch is a large
    share of its time; the C++ wrapper removes it and fuses the elementwise work (1.1-1.2x for
    one-step prediction with the paper Pong model at batch 16, ``benchmarks/bench_model.py``). It
    needs a C++ compiler and the Python headers; the first call compiles (15-70 s on 2 cores,
    less once Inductor's cache is warm), one graph serves every batch size and position.
    """
    global _COMPILED_STEP
    if _COMPILED_STEP is None:
        _COMPILED_STEP = torch.compile(decode_step, dynamic=True, options={"cpp_wrapper": True})
    return _COMPILED_STEP


def generate_cached(
    model: nn.Module,
    memory: torch.Tensor,
    pick: Callable[[torch.Tensor], torch.Tensor],
    *,
    compile: bool = False,
    return_logits: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
    """All ``N`` tokens ``int64 [B, N]`` of a frame from ``memory [B, M, W]``, one position per step
    with preallocated self-attention keys/values and the cross-attention folded once per frame.

    Args:
        model: the :class:`~torchrl_compas.models.transformer.ActionSlotTransformer` (its blocks,
            embeddings, final norm and head are read).
        memory: from :meth:`ActionSlotTransformer.memory`.
        pick: the next token ``[B]`` from the logits ``[B, V]`` (argmax or a sample).
        compile: run each step through :func:`compiled_decode_step`.
        return_logits: also return the logits ``[B, N, V]`` of every step.
    """
    b, n = memory.shape[0], model.num_tokens
    tokens = torch.empty(b, n, dtype=torch.long, device=memory.device)
    layers = [DecodeLayer.from_block(block, memory) for block in model.blocks]
    caches = [KVCache(n) for _ in model.blocks]
    if compile:
        # the compiled graph writes into existing buffers: allocate them here
        dev = memory.device.type
        dtype = torch.get_autocast_dtype(dev) if torch.is_autocast_enabled(dev) else memory.dtype
        heads = model.cfg.heads
        for cache in caches:
            cache.allocate(b, heads, model.cfg.width // heads, dtype, memory.device)
    step = compiled_decode_step() if compile else decode_step
    norm = model.norm
    args = (
        model.token_embedding.weight,
        model.position_embedding[0],
        norm.weight,
        norm.bias,
        norm.eps,
        model.head.weight,
    )
    token = torch.full((b,), model.bos, dtype=torch.long, device=memory.device)
    all_logits = []
    for i in range(n):
        logits = step(token, i, layers, caches, *args)  # [B, V]
        token = pick(logits)  # [B]
        tokens[:, i] = token
        if return_logits:
            all_logits.append(logits)
    return (tokens, torch.stack(all_logits, dim=1)) if return_logits else tokens
