"""Default TensorDict keys, in one place.

Every factory and loss takes its keys as arguments; these are only the defaults. A key may be a
string or a nested tuple (``("next", "pixels")``).
"""

from __future__ import annotations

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
