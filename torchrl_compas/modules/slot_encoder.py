"""TensorDict wrapper of the slot encoder."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas import keys as K
from torchrl_compas._checks import check_tokens, fold, get_key, unfold
from torchrl_compas.models.slot_attention import SlotEncoder


class SlotEncoderModule(TensorDictModuleBase):
    """dVAE tokens to slots.

    Reads ``tokens int64 [*, N]`` and writes ``slots [*, K, D]`` and ``slot_attention [*, K, N]``
    (softmax over slots, the object masks on the token grid).

    The initial slots are random. For reproducible encodings pass a generator to :meth:`encode`,
    or set :attr:`generator` (used by ``forward``, e.g. inside a world-model rollout).

    Any module with the same keys can take this one's place in
    :func:`~torchrl_compas.make_compas_world_model`.

    Args:
        encoder: the network.
        tokens_key: input tokens.
        slots_key: output slots.
        attention_key: output attention masks (None: not written).
        generator: default generator for the initial slots.

    Attributes:
        fixed_init_seed: when set, every call draws its initial slots afresh from this seed, one
            draw shared by the whole batch: encoding becomes a deterministic function of the
            tokens alone (evaluation sets it, so that no per-episode noise links two encodings).

    Examples:
        >>> from torchrl_compas.config import SlotEncoderConfig
        >>> from tensordict import TensorDict
        >>> enc = SlotEncoderModule(SlotEncoder(SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=16), 32, 16))
        >>> td = enc(TensorDict(tokens=torch.randint(0, 32, (4, 16)), batch_size=[4]))
        >>> td["slots"].shape, td["slot_attention"].shape
        (torch.Size([4, 3, 16]), torch.Size([4, 3, 16]))
    """

    def __init__(
        self,
        encoder: SlotEncoder,
        *,
        tokens_key: NestedKey = K.TOKENS,
        slots_key: NestedKey = K.SLOTS,
        attention_key: NestedKey | None = K.SLOT_ATTENTION,
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.tokens_key = tokens_key
        self.slots_key = slots_key
        self.attention_key = attention_key
        self.generator = generator
        self.fixed_init_seed: int | None = None
        self.in_keys = [tokens_key]
        self.out_keys = [slots_key] + ([attention_key] if attention_key is not None else [])

    @property
    def takes_initial_slots(self) -> bool:
        """Whether :meth:`encode` accepts ``slots=`` (not with ``init="farthest"``)."""
        return self.encoder.slot_attention.takes_initial_slots

    def encode(
        self,
        tokens: torch.Tensor,
        generator: torch.Generator | int | None = None,
        slots: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``tokens [*, N]`` -> ``(slots [*, K, D], attention [*, K, N])``.

        Args:
            tokens: token indices.
            generator: a generator or an int seed for the initial slots (default:
                :attr:`generator`).
            slots: optional initial slots ``[*, K, D]``.
        """
        tokens = check_tokens(tokens, self.encoder.num_tokens, self.encoder.vocab_size)
        flat, lead = fold(tokens, 1)
        init = fold(slots, 2)[0] if slots is not None else None
        sa = self.encoder.slot_attention
        if init is None and self.fixed_init_seed is not None and sa.takes_initial_slots:
            dtype = sa.slots_mu.dtype
            init = sa.initial_slots(
                flat.shape[0], int(self.fixed_init_seed), device=flat.device, dtype=dtype, shared=True
            )
        out, attn = self.encoder(flat, generator=self.generator if generator is None else generator, slots=init)
        return unfold(out, lead), unfold(attn, lead)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tokens = get_key(tensordict, self.tokens_key, "dVAE tokens [*, N]")
        slots, attn = self.encode(tokens)
        tensordict.set(self.slots_key, slots)
        if self.attention_key is not None:
            tensordict.set(self.attention_key, attn)
        return tensordict


@contextmanager
def fixed_slot_init(slot_encoder: TensorDictModuleBase, seed: int) -> Iterator[None]:
    """Within the block, a :class:`SlotEncoderModule` starts every encoding from one
    initialisation drawn from ``seed``, so that encoding is a function of the tokens alone; the
    old setting is restored. Other slot encoders are left as they are (world models call this
    through their ``fixed_slot_init(seed)``)."""
    if not isinstance(slot_encoder, SlotEncoderModule):
        yield
        return
    old, slot_encoder.fixed_init_seed = slot_encoder.fixed_init_seed, seed
    try:
        yield
    finally:
        slot_encoder.fixed_init_seed = old
