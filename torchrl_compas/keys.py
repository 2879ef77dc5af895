"""TensorDict keys, in one place: the defaults, :class:`COMPASKeys` (the keys of one world model)
and :func:`next_key`.

Every factory takes a :class:`COMPASKeys`; the constants below are only its defaults. A key may be
a string or a nested tuple (``("next", "pixels")``).
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict.utils import NestedKey, unravel_key

PIXELS = "pixels"
"""Observed frame, ``uint8 [*, 3, H, W]`` or float in ``[0, 1]``."""
ACTION = "action"
"""Agent action, ``[*, A]``: one-hot for discrete spaces, the raw vector for continuous ones."""
NEXT = "next"
"""TorchRL's sub-tensordict for the observation after the action."""
TOKENS = "tokens"
"""dVAE token indices of a frame, ``int64 [*, N]``."""
RECONSTRUCTION = "reconstruction"
"""dVAE reconstruction of ``pixels``, float ``[*, 3, H, W]``."""
SLOTS = "slots"
"""Slot-attention slots, ``[*, K, D]``."""
SLOT_ATTENTION = "slot_attention"
"""Slot-attention masks (softmax over slots), ``[*, K, N]``."""
TOKEN_LOGITS = "token_logits"
"""Transformer logits over the vocabulary, ``[*, N, V]``."""
REWARD = "reward"
"""Predicted reward, ``[*, 1]``."""


def next_key(key: NestedKey) -> NestedKey:
    """The key of ``key`` in the frame after the action: ``("next", *key)``.

    Examples:
        >>> next_key("slots"), next_key(("obs", "rgb"))
        (('next', 'slots'), ('next', 'obs', 'rgb'))
    """
    return unravel_key((NEXT, key))


@dataclass
class COMPASKeys:
    """The keys one world model reads and writes (``("next", key)`` for the next frame).

    COMPAS uses all of them; C-SWM uses ``pixels``, ``action``, ``slots`` (its object embeddings),
    ``slot_attention`` (its object feature maps) and ``reward``.

    Examples:
        >>> COMPASKeys(pixels=("obs", "rgb")).pixels, COMPASKeys().tokens
        (('obs', 'rgb'), 'tokens')
    """

    pixels: NestedKey = PIXELS
    action: NestedKey = ACTION
    tokens: NestedKey = TOKENS
    slots: NestedKey = SLOTS
    slot_attention: NestedKey = SLOT_ATTENTION
    reconstruction: NestedKey = RECONSTRUCTION
    token_logits: NestedKey = TOKEN_LOGITS
    reward: NestedKey = REWARD
