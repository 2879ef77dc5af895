"""COMPAS transition: next slots through token space."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas import keys as K
from torchrl_compas._checks import get_key
from torchrl_compas.keys import next_key
from torchrl_compas.modules.transformer import ActionSlotTransformerModule


class COMPASTransition(TensorDictModuleBase):
    """(slots_t, a_t) -> (tokens_t+1, slots_t+1).

    Generates the next frame's tokens with the transformer's key/value cache, then re-encodes
    them with the slot encoder (any module reading ``tokens_key`` and writing ``slots_key``).

    Reads ``slots [*, K, D]`` and ``action [*, A]``; writes ``("next", tokens) int64 [*, N]`` and
    ``("next", slots) [*, K, D]``.

    Args:
        transformer: the action-slot transformer module.
        slot_encoder: a TensorDict module ``tokens_key -> slots_key``.
        slots_key: the slots read (the next frame's are written to ``("next", slots_key)``).
        action_key: the action read.
        tokens_key: the tokens (the next frame's are written to ``("next", tokens_key)``).
        greedy: argmax decoding (default) or sampling at ``temperature``.
        temperature: sampling temperature.
        generator: seeds sampling.
        use_cache: decode with the key/value cache (default); ``False`` recomputes the prefix at
            every position (the slow reference).
        compile: run the cached decode step through ``torch.compile`` with Inductor's C++
            wrapper (same tokens, 1.1-1.2x faster on CPU after a one-off compilation; needs a C++
            compiler). See :func:`torchrl_compas.models.decode.compiled_decode_step`.
    """

    def __init__(
        self,
        transformer: ActionSlotTransformerModule,
        slot_encoder: TensorDictModuleBase,
        *,
        slots_key: NestedKey = K.SLOTS,
        action_key: NestedKey = K.ACTION,
        tokens_key: NestedKey = K.TOKENS,
        greedy: bool = True,
        temperature: float = 1.0,
        generator: torch.Generator | None = None,
        use_cache: bool = True,
        compile: bool = False,
    ) -> None:
        super().__init__()
        self.transformer = transformer
        self.slot_encoder = slot_encoder
        self.slots_key = slots_key
        self.action_key = action_key
        self.tokens_key = tokens_key
        self.greedy = greedy
        self.temperature = temperature
        self.generator = generator
        self.use_cache = use_cache
        self.compile = compile
        self.in_keys = [slots_key, action_key]
        self.out_keys = [next_key(tokens_key), next_key(slots_key)]

    def encode_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """Slots ``[*, K, D]`` of ``tokens [*, N]`` through the slot encoder's keys."""
        td = TensorDict({self.tokens_key: tokens}, batch_size=tokens.shape[:-1])
        return self.slot_encoder(td).get(self.slots_key)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        slots = get_key(tensordict, self.slots_key, "slots [*, K, D]")
        action = get_key(tensordict, self.action_key, "action [*, A]")
        tokens = self.transformer.generate(
            slots,
            action,
            greedy=self.greedy,
            temperature=self.temperature,
            generator=self.generator,
            use_cache=self.use_cache,
            compile=self.compile,
        )
        tensordict.set(next_key(self.tokens_key), tokens)
        tensordict.set(next_key(self.slots_key), self.encode_tokens(tokens))
        return tensordict
