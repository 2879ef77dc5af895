"""torchrl_compas: COMPAS, an action-conditioned object-centric world model, as TorchRL components.

The public entry points::

    from torchrl_compas import COMPASConfig, make_compas_world_model, COMPASLoss
"""

from __future__ import annotations

from torchrl_compas.config import (
    COMPASConfig,
    RewardHeadConfig,
    SlotEncoderConfig,
    TokenizerConfig,
    TransformerConfig,
)
from torchrl_compas.modules import COMPASKeys, COMPASWorldModel, make_compas_world_model
from torchrl_compas.objectives import COMPASLoss

__version__ = "0.1.0"

__all__ = [
    "COMPASConfig",
    "COMPASKeys",
    "COMPASLoss",
    "COMPASWorldModel",
    "RewardHeadConfig",
    "SlotEncoderConfig",
    "TokenizerConfig",
    "TransformerConfig",
    "make_compas_world_model",
]
