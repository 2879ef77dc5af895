"""Action-slot transformer: an autoregressive token decoder conditioned on slots and an action.

Dimensions: B batch, K slots, D slot width, A action size, M = K + 1 memory length (slots plus one
action token), N tokens per frame, L <= N decoded positions, W width, H heads, V vocabulary.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from torchrl_compas.config import TransformerConfig
from torchrl_compas.models.attention import attention
from torchrl_compas.models.decode import generate_cached


class CausalSelfAttention(nn.Module):
    """Multi-head causal self-attention over decoded positions (over all positions when
    ``cfg.parallel``: nothing is decoded one by one, so nothing needs hiding)."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        self.heads = cfg.heads
        self.causal = not cfg.parallel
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
        """``x: [B, L, W]`` -> ``[B, L, W]``; position i attends to positions ``<= i`` (to all
        ``L`` when not causal)."""
        q, k, v = self._split(x)
        p = self.dropout if self.training else 0.0
        return self._merge(attention(q, k, v, dropout_p=p, is_causal=self.causal))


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

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """``x: [B, L, W]``, ``kv`` from :meth:`memory_kv` -> ``[B, L, W]``."""
        b, length, w = x.shape
        q = self.q(x).view(b, length, self.heads, w // self.heads).transpose(1, 2)
        p = self.dropout if self.training else 0.0
        y = attention(q, kv[0], kv[1], dropout_p=p)
        return self.proj(y.transpose(1, 2).reshape(b, length, w))


class MLP(nn.Module):
    """The block's feed-forward: ``fc_in`` (W -> mlp_ratio * W), GELU, ``fc_out``, dropout."""

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        self.fc_in = nn.Linear(cfg.width, cfg.mlp_ratio * cfg.width)
        self.act = nn.GELU()
        self.fc_out = nn.Linear(cfg.mlp_ratio * cfg.width, cfg.width)
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.fc_out(self.act(self.fc_in(x))))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # checkpoints from before the MLP had names: an nn.Sequential (0: fc_in, 2: fc_out)
        for old, new in (("0.", "fc_in."), ("2.", "fc_out.")):
            for name in ("weight", "bias"):
                if prefix + old + name in state_dict and prefix + new + name not in state_dict:
                    state_dict[prefix + new + name] = state_dict.pop(prefix + old + name)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


class Block(nn.Module):
    """Pre-LN decoder block: causal self-attention, cross-attention to memory, MLP.

    :class:`~torchrl_compas.models.decode.DecodeLayer` lays the same block out for cached
    decoding; a new submodule here must be added there too (``tests/models/test_decode.py``).
    """

    def __init__(self, cfg: TransformerConfig) -> None:
        super().__init__()
        w = cfg.width
        self.norm_self = nn.LayerNorm(w)
        self.self_attn = CausalSelfAttention(cfg)
        self.norm_cross = nn.LayerNorm(w)
        self.cross_attn = CrossAttention(cfg)
        self.norm_mlp = nn.LayerNorm(w)
        self.mlp = MLP(cfg)

    def forward(self, x: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        x = x + self.self_attn(self.norm_self(x))
        x = x + self.cross_attn(self.norm_cross(x), kv)
        return x + self.mlp(self.norm_mlp(x))


class ActionSlotTransformer(nn.Module):
    """Predicts the ``N`` tokens of a frame from slots and one action token.

    The memory is ``K`` projected slots plus one action token: a learned projection of the action
    (one-hot for discrete spaces, the raw vector for continuous ones), or, for the "no-op" branch
    (L_t), a learned embedding of its own, never the projection of a zero vector (for joint-target
    actions a zero vector is a real action). The decoder input is BOS followed by the shifted
    token embeddings plus learned positions; output ``i`` predicts token ``i``. With
    ``cfg.parallel`` every input is BOS plus its position, so each token is predicted from the
    memory and the positions alone, and :meth:`generate` takes one pass per frame.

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
        for block, kv in zip(self.blocks, self._memory_kv(memory), strict=True):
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
            memory only (from the memory alone when ``cfg.parallel``). In training,
            ``cfg.input_mask`` of the inputs after BOS are hidden (replaced by BOS).
        """
        if self.cfg.parallel:
            return self._decode(torch.full_like(tokens, self.bos), memory)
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
            use_cache: the decode engine (:func:`~torchrl_compas.models.decode.generate_cached`):
                one new position per step with preallocated self-attention keys/values and the
                cross-attention folded once. ``False`` recomputes the whole prefix at every step:
                the slow reference the tests compare against.
            compile: run each cached step through
                :func:`~torchrl_compas.models.decode.compiled_decode_step` (same tokens; faster on
                CPU once compiled; ignored without the cache).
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
        def pick(logits: torch.Tensor) -> torch.Tensor:
            return self._pick(logits, greedy, temperature, generator)

        b, n = memory.shape[0], self.num_tokens
        if self.cfg.parallel:  # one pass: every position from the memory alone
            input_ids = torch.full((b, n), self.bos, dtype=torch.long, device=memory.device)
            logits = self._decode(input_ids, memory)
            tokens = pick(logits.reshape(b * n, -1)).view(b, n)
            return (tokens, logits) if return_logits else tokens
        if use_cache:
            return generate_cached(self, memory, pick, compile=compile, return_logits=return_logits)
        # the reference: the whole prefix recomputed at every position
        tokens = torch.empty(b, n, dtype=torch.long, device=memory.device)
        input_ids = torch.full((b, n), self.bos, dtype=torch.long, device=memory.device)
        all_logits = []
        for i in range(n):
            logits = self._decode(input_ids[:, : i + 1], memory)[:, -1]
            token = pick(logits)
            tokens[:, i] = token
            if i + 1 < n:
                input_ids[:, i + 1] = token
            if return_logits:
                all_logits.append(logits)
        return (tokens, torch.stack(all_logits, dim=1)) if return_logits else tokens
