"""Plain ``nn.Module`` networks (tensors in, tensors out); they know nothing of TensorDict."""

from __future__ import annotations

from torchrl_compas.models.decode import KVCache
from torchrl_compas.models.dvae import DVAE
from torchrl_compas.models.reward import SlotRewardHead
from torchrl_compas.models.slot_attention import SlotAttention, SlotEncoder
from torchrl_compas.models.slot_dynamics import SlotDynamics
from torchrl_compas.models.transformer import ActionSlotTransformer

__all__ = [
    "ActionSlotTransformer",
    "DVAE",
    "KVCache",
    "SlotAttention",
    "SlotDynamics",
    "SlotEncoder",
    "SlotRewardHead",
]
