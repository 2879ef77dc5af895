"""Action-slot transformer: an autoregressive token decoder conditioned on slots and an action.

Dimensions: B batch, K slots, D slot width, A action size, M = K + 1 memory length (slots plus one
action token), N tokens per frame, L <= N decoded positions, W width, H heads, V vocabulary.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_compas.config import TransformerConfig

_SHORT_MEMORY = 64  # memory length up to which CPU low-precision attention uses plain matmuls


def attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, *, dropout_p: float = 0.0, is_causal: bool = False
) -> torch.Tensor:
    """``scaled_dot_product_attention`` on ``[B, H, L, hd]``; on CPU, bf16/fp16 run in fp32.

    PyTorch's CPU flash-attention backward is 1.5x (causal, L = 256) to 10x (cross-attention to a
    6-entry memory) slower in bf16 than in fp32 on our benchmark machine, so under CPU autocast
    the causal attention core is upcast, and attention to a short memory (``<= 64`` keys: the
    slots and the action) is two low-precision matmuls around an fp32 softmax; on GPU the
    native low-precision kernels are kept.
    """
    if q.device.type == "cpu" and (
        q.dtype in (torch.bfloat16, torch.float16) or torch.is_autocast_enabled("cpu")
    ):
        if not is_causal and k.shape[-2] <= _SHORT_MEMORY:
            # Cross-attention to a few memory entries: two low-precision matmuls (AMX) and an
            # fp32 softmax beat the fp32 flash kernel plus its casts (fwd + bwd 8.7 vs 10 ms).
            scores = torch.matmul(q, k.transpose(-1, -2)).float() * q.shape[-1] ** -0.5
            attn = F.dropout(scores.softmax(dim=-1), dropout_p, training=dropout_p > 0)
            return torch.matmul(attn.to(v.dtype), v).to(q.dtype)
        with torch.autocast("cpu", enabled=False):  # CPU autocast would cast SDPA back to bf16
            out = F.scaled_dot_product_attention(
                q.float(), k.float(), v.float(), dropout_p=dropout_p, is_causal=is_causal
            )
        return out.to(q.dtype)
    return F.scaled_dot_product_attention(q, k, v, dropout_p=dropout_p, is_causal=is_causal)


class KVCache:
    """Preallocated self-attention keys and values of one layer, ``[B, H, N, W / H]`` each.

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


class CausalSelfAttention(nn.Module):
    """Multi-head causal self-attention over decoded positions."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.qkv = nn.Linear(cfg.width, 3 * cfg.width)
        self.proj = nn.Linear(cfg.width, cfg.width)
        self.dropout = cfg.dropout

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, length, w = x.shape
        q, k, v = self.qkv(x).view(b, length, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        return q, k, v  # each [B, H, L, hd]

    def _merge(self, y: torch.Tensor) -> torch.Tensor:
        b, h, length, hd = y.shape
        return self.proj(y.transpose(1, 2).reshape(b, length, h * hd))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x: [B, L, W]`` -> ``[B, L, W]``; position i attends to positions ``<= i``."""
        q, k, v = self._split(x)
        p = self.dropout if self.training else 0.0
        return self._merge(attention(q, k, v, dropout_p=p, is_causal=True))


class CrossAttention(nn.Module):
    """Multi-head attention from decoded positions to the slot + action memory."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.q = nn.Linear(cfg.width, cfg.width)
        self.kv = nn.Linear(cfg.width, 2 * cfg.width)
        self.proj = nn.Linear(cfg.width, cfg.width)
        self.dropout = cfg.dropout

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values ``[B, H, M, hd]`` of ``memory: [B, M, W]`` (computed once per frame)."""
        b, m, w = memory.shape
        k, v = self.kv(memory).view(b, m, 2, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        return k, v

    def folded_memory(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fold the query and output projections into the memory, for one-position decoding.

        With ``q_h = x Wq_h^T + bq_h``, the scores of head h are ``x (s Wq_h^T k_h^T) + s bq_h k_h^T``
        and the output is ``sum_h attn_h (v_h Wp_h^T) + bp``: per step that is two ``bmm`` and a
        softmax instead of two linears and an attention call.

        Returns:
            ``score_weight [B, W, H * M]``, ``score_bias [B, 1, H * M]``, ``values [B, H * M, W]``.
        """
        b, m, w = memory.shape
        h, hd = self.heads, w // self.heads
        k, v = self.memory_kv(memory)  # [B, H, M, hd]
        scale = hd**-0.5
        wq = self.q.weight.view(h, hd, w)  # [H, hd, W]
        score_weight = torch.einsum("hdw,bhmd->bwhm", wq, k).reshape(b, w, h * m) * scale
        score_bias = torch.einsum("hd,bhmd->bhm", self.q.bias.view(h, hd), k).reshape(b, 1, h * m) * scale
        wp = self.proj.weight.view(w, h, hd)  # [W, H, hd]
        values = torch.einsum("bhmd,whd->bhmw", v, wp).reshape(b, h * m, w)
        return score_weight, score_bias, values

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``x: [B, L, W]``, ``kv`` from :meth:`memory_kv` -> ``[B, L, W]``."""
        b, length, w = x.shape
        q = self.q(x).view(b, length, self.heads, w // self.heads).transpose(1, 2)
        p = self.dropout if self.training else 0.0
        y = attention(q, kv[0], kv[1], dropout_p=p)
        return self.proj(y.transpose(1, 2).reshape(b, length, w))


class Block(nn.Module):
    """Pre-LN decoder block: causal self-attention, cross-attention to memory, MLP."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        w = cfg.width
        self.norm_self = nn.LayerNorm(w)
        self.self_attn = CausalSelfAttention(cfg)
        self.norm_cross = nn.LayerNorm(w)
        self.cross_attn = CrossAttention(cfg)
        self.norm_mlp = nn.LayerNorm(w)
        self.mlp = nn.Sequential(
            nn.Linear(w, cfg.mlp_ratio * w),
            nn.GELU(),
            nn.Linear(cfg.mlp_ratio * w, w),
            nn.Dropout(cfg.dropout),
        )

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        x = x + self.self_attn(self.norm_self(x))
        x = x + self.cross_attn(self.norm_cross(x), kv)
        return x + self.mlp(self.norm_mlp(x))

    def decode_layer(self, memory: torch.Tensor) -> DecodeLayer:
        """This block's parameters laid out for :func:`decode_position`, for one ``memory``."""
        sa, ca = self.self_attn, self.cross_attn
        score_weight, score_bias, values = ca.folded_memory(memory)
        return DecodeLayer(
            self.norm_self.weight, self.norm_self.bias,
            sa.qkv.weight.t().contiguous(), sa.qkv.bias,
            sa.proj.weight.t().contiguous(), sa.proj.bias,
            self.norm_cross.weight, self.norm_cross.bias,
            score_weight, score_bias, values, ca.proj.bias,
            self.norm_mlp.weight, self.norm_mlp.bias,
            self.mlp[0].weight.t().contiguous(), self.mlp[0].bias,
            self.mlp[2].weight.t().contiguous(), self.mlp[2].bias,
            sa.heads, self.norm_self.eps,
        )  # fmt: skip


class DecodeLayer(NamedTuple):
    """One block's tensors for single-position decoding: dense weights transposed for ``addmm``
    (~25% faster than ``linear`` at B = 16), the cross-attention folded into the memory
    (:meth:`CrossAttention.folded_memory`), plain attributes instead of module lookups."""

    ln1_w: torch.Tensor
    ln1_b: torch.Tensor
    qkv_t: torch.Tensor
    qkv_b: torch.Tensor
    proj_t: torch.Tensor
    proj_b: torch.Tensor
    ln2_w: torch.Tensor
    ln2_b: torch.Tensor
    score_weight: torch.Tensor
    score_bias: torch.Tensor
    values: torch.Tensor
    cross_b: torch.Tensor
    ln3_w: torch.Tensor
    ln3_b: torch.Tensor
    fc_t: torch.Tensor
    fc_b: torch.Tensor
    fc2_t: torch.Tensor
    fc2_b: torch.Tensor
    heads: int
    eps: float


def decode_position(x: torch.Tensor, pos: int, cache: KVCache, p: DecodeLayer) -> torch.Tensor:
    """One block on one new position ``x: [B, W]`` at index ``pos`` -> ``[B, W]``.

    Same function as :meth:`Block.forward` at that position, with the keys/values of positions
    ``< pos`` read from ``cache`` and those of ``pos`` written into it. At one position per call,
    dispatch and attribute lookups are most of the cost, hence a flat function on plain tensors.
    """
    b, w = x.shape
    shape = (w,)
    h = F.layer_norm(x, shape, p.ln1_w, p.ln1_b, p.eps)
    qkv = torch.addmm(p.qkv_b, h, p.qkv_t).view(b, 3, p.heads, 1, w // p.heads)
    k, v = cache.append(pos, qkv[:, 1], qkv[:, 2])
    y = attention(qkv[:, 0], k, v)  # [B, H, 1, hd]
    x = torch.addmm(p.proj_b, y.reshape(b, w), p.proj_t).add_(x)
    h = F.layer_norm(x, shape, p.ln2_w, p.ln2_b, p.eps)
    scores = torch.baddbmm(p.score_bias, h.unsqueeze(1), p.score_weight).view(b, p.heads, -1)
    attn = scores.softmax(dim=-1).view(b, 1, -1)
    x = torch.baddbmm(p.cross_b, attn, p.values).view(b, w).add_(x)
    h = F.layer_norm(x, shape, p.ln3_w, p.ln3_b, p.eps)
    h = F.gelu(torch.addmm(p.fc_b, h, p.fc_t))
    return torch.addmm(p.fc2_b, h, p.fc2_t).add_(x)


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
    for layer, cache in zip(layers, caches):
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


class ActionSlotTransformer(nn.Module):
    """Predicts the ``N`` tokens of a frame from slots and one action token.

    The memory is ``K`` projected slots plus one action token: a learned projection of the action
    (one-hot for discrete spaces, the raw vector for continuous ones), or, for the "no-op" branch
    (L_t), a learned embedding of its own, never the projection of a zero vector (for joint-target
    actions a zero vector is a real action). The decoder input is BOS followed by the shifted
    token embeddings plus learned positions; output ``i`` predicts token ``i``.

    Args:
        cfg: the transformer configuration.
        vocab_size: ``V``.
        num_tokens: ``N``.
        slot_dim: ``D``.
        action_dim: ``A``.

    Examples:
        >>> net = ActionSlotTransformer(TransformerConfig(layers=2, heads=2, width=32), 32, 16, 16, 6)
        >>> memory = net.memory(torch.randn(2, 3, 16), torch.eye(6)[:2])     # [B, K + 1, W]
        >>> tuple(net(memory, torch.randint(0, 32, (2, 16))).shape)          # [B, N, V]
        (2, 16, 32)
        >>> tuple(net.generate(memory).shape)                                # [B, N]
        (2, 16)
    """

    def __init__(
        self,
        cfg: TransformerConfig,
        vocab_size: int,
        num_tokens: int,
        slot_dim: int,
        action_dim: int,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.vocab_size = vocab_size
        self.num_tokens = num_tokens
        self.action_dim = action_dim
        w = cfg.width
        self.bos = vocab_size  # index of the BOS embedding
        self.token_embedding = nn.Embedding(vocab_size + 1, w)
        self.position_embedding = nn.Parameter(torch.zeros(1, num_tokens, w))
        self.slot_proj = nn.Linear(slot_dim, w)
        self.action_proj = nn.Sequential(nn.Linear(action_dim, w), nn.GELU(), nn.Linear(w, w))
        self.noop_embedding = nn.Parameter(torch.zeros(w))
        # LayerNorm on the memory: un-normalised, the projected slots enter cross-attention at
        # ~1/13 and the action token at ~1/150 of the LayerNorm'd decoder stream's scale (GPT-2
        # init), and the decoder learns from its prefix long before it reads the slots.
        self.memory_norm = nn.LayerNorm(w) if cfg.memory_norm else nn.Identity()
        self.input_dropout = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(w)
        self.head = nn.Linear(w, vocab_size, bias=False)
        self.apply(self._init_weights)
        for name, p in self.named_parameters():
            if name.endswith("proj.weight") and "blocks" in name:  # residual projections
                nn.init.normal_(p, mean=0.0, std=0.02 / math.sqrt(2 * cfg.layers))
        nn.init.normal_(self.position_embedding, std=0.02)
        nn.init.normal_(self.noop_embedding, std=0.02)

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            nn.init.normal_(module.weight, mean=0.0, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.Embedding):
            nn.init.normal_(module.weight, mean=0.0, std=0.02)

    # ----------------------------------------------------------------------------------- memory
    def action_token(self, action: torch.Tensor | None, batch: int | None = None) -> torch.Tensor:
        """Action token ``[B, W]``: the projection of ``action: [B, A]``, or the no-op embedding
        (repeated ``batch`` times) when ``action`` is None."""
        if action is None:
            if batch is None:
                raise ValueError("action_token(None) needs the batch size: pass batch=B.")
            return self.noop_embedding.expand(batch, -1)
        return self.action_proj(action.to(self.noop_embedding.dtype))

    def memory(self, slots: torch.Tensor, action: torch.Tensor | None = None) -> torch.Tensor:
        """Cross-attention memory ``[B, K + 1, W]`` from ``slots: [B, K, D]`` and ``action: [B, A]``
        (None: the learned no-op token, the L_t branch)."""
        token = self.action_token(action, slots.shape[0])
        return self.memory_norm(torch.cat([self.slot_proj(slots), token.unsqueeze(1)], dim=1))

    def _memory_kv(self, memory: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [block.cross_attn.memory_kv(memory) for block in self.blocks]

    # ------------------------------------------------------------------------- teacher forcing
    def _embed_inputs(self, input_ids: torch.Tensor) -> torch.Tensor:
        length = input_ids.shape[1]
        x = self.token_embedding(input_ids) + self.position_embedding[:, :length]
        return self.input_dropout(x)

    def _decode(self, input_ids: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """Logits ``[B, L, V]`` for decoder inputs ``[B, L]`` (BOS first), no cache."""
        x = self._embed_inputs(input_ids)
        for block, kv in zip(self.blocks, self._memory_kv(memory)):
            x = block(x, kv)
        return self.head(self.norm(x))

    def shift_right(self, tokens: torch.Tensor) -> torch.Tensor:
        """Decoder inputs ``[B, L]``: BOS followed by ``tokens[:, :-1]``."""
        bos = tokens.new_full((tokens.shape[0], 1), self.bos)
        return torch.cat([bos, tokens[:, :-1]], dim=1)

    def forward(self, memory: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """Teacher-forced logits.

        Args:
            memory: ``[B, M, W]`` from :meth:`memory`.
            tokens: ``int64 [B, L]`` target tokens (``L <= N``).

        Returns:
            ``[B, L, V]``: logits at ``i`` predict ``tokens[:, i]`` from ``tokens[:, :i]`` and the
            memory only. In training, ``cfg.input_mask`` of the inputs after BOS are hidden
            (replaced by BOS).
        """
        input_ids = self.shift_right(tokens)
        p = self.cfg.input_mask
        if self.training and p > 0:
            # hide part of the prefix (never BOS): the decoder must read the memory to predict
            hidden = torch.rand(input_ids.shape, device=input_ids.device) < p
            hidden[:, 0] = False
            input_ids = input_ids.masked_fill(hidden, self.bos)
        return self._decode(input_ids, memory)

    # ------------------------------------------------------------------------------ generation
    def _pick(
        self, logits: torch.Tensor, greedy: bool, temperature: float, generator: torch.Generator | None
    ) -> torch.Tensor:
        """Next token ``[B]`` from logits ``[B, V]``: argmax, or a Gumbel-max sample."""
        if greedy:
            return logits.argmax(dim=-1)
        u = torch.rand(logits.shape, generator=generator, device=logits.device, dtype=torch.float32)
        gumbel = -torch.log(-torch.log(u.clamp(1e-10, 1.0 - 1e-7)))
        return (logits.float() / temperature + gumbel).argmax(dim=-1)

    def generate(
        self,
        memory: torch.Tensor,
        *,
        greedy: bool = True,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        use_cache: bool = True,
        compile: bool = False,
        return_logits: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Decode all ``N`` tokens of a frame autoregressively.

        Args:
            memory: ``[B, M, W]`` from :meth:`memory`.
            greedy: argmax decoding; otherwise sample at ``temperature`` (Gumbel-max, drawing
                ``[B, V]`` uniforms from ``generator`` per position).
            temperature: sampling temperature (> 0), ignored when greedy.
            generator: seeds sampling.
            use_cache: one new position per step with preallocated self-attention keys/values
                and cross-attention keys/values computed once. ``False`` recomputes the whole
                prefix at every step: the slow reference the tests compare against.
            compile: run each cached step through :func:`compiled_decode_step` (same tokens;
                faster on CPU once compiled; ignored without the cache).
            return_logits: also return the logits ``[B, N, V]`` used at each step.

        Returns:
            tokens ``int64 [B, N]`` (and logits ``[B, N, V]`` when asked).
        """
        if not greedy and not temperature > 0:
            raise ValueError(f"temperature must be > 0 for sampling; got {temperature}.")
        # inference mode: ~6% less dispatch overhead per decode step than no_grad; the outputs
        # are cloned outside it so that callers may use them in autograd (e.g. as embeddings' ids)
        with torch.inference_mode():
            out = self._generate(memory, greedy, temperature, generator, use_cache, compile, return_logits)
        return tuple(t.clone() for t in out) if isinstance(out, tuple) else out.clone()

    def _generate(self, memory, greedy, temperature, generator, use_cache, compile, return_logits):
        b, n = memory.shape[0], self.num_tokens
        tokens = torch.empty(b, n, dtype=torch.long, device=memory.device)
        all_logits = [] if return_logits else None
        if use_cache:
            layers = [block.decode_layer(memory) for block in self.blocks]
            caches = [KVCache(n) for _ in self.blocks]
            if compile:
                # the compiled graph writes into existing buffers: allocate them here
                dev = memory.device.type
                dtype = torch.get_autocast_dtype(dev) if torch.is_autocast_enabled(dev) else memory.dtype
                hd = self.cfg.width // self.cfg.heads
                for cache in caches:
                    cache.allocate(b, self.cfg.heads, hd, dtype, memory.device)
            step = compiled_decode_step() if compile else decode_step
            norm = self.norm
            args = (self.token_embedding.weight, self.position_embedding[0], norm.weight, norm.bias, norm.eps, self.head.weight)
            token = torch.full((b,), self.bos, dtype=torch.long, device=memory.device)
            for i in range(n):
                logits = step(token, i, layers, caches, *args)  # [B, V]
                token = self._pick(logits, greedy, temperature, generator)  # [B]
                tokens[:, i] = token
                if all_logits is not None:
                    all_logits.append(logits)
        else:
            input_ids = torch.full((b, n), self.bos, dtype=torch.long, device=memory.device)
            for i in range(n):
                logits = self._decode(input_ids[:, : i + 1], memory)[:, -1]
                token = self._pick(logits, greedy, temperature, generator)
                tokens[:, i] = token
                if i + 1 < n:
                    input_ids[:, i + 1] = token
                if all_logits is not None:
                    all_logits.append(logits)
        if all_logits is not None:
            return tokens, torch.stack(all_logits, dim=1)
        return tokens
