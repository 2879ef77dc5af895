"""TensorDict modules: the only place where keys meet networks."""

from __future__ import annotations

from torchrl_compas.modules.slot_encoder import SlotEncoderModule
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.tokenizer import TokenizerModule
from torchrl_compas.modules.transformer import ActionSlotTransformerModule
from torchrl_compas.modules.transition import COMPASTransition
from torchrl_compas.modules.world_model import (
    COMPASKeys,
    COMPASWorldModel,
    action_size_from_spec,
    make_compas_world_model,
)

__all__ = [
    "ActionSlotTransformerModule",
    "COMPASKeys",
    "COMPASTransition",
    "COMPASWorldModel",
    "SlotEncoderModule",
    "SlotSpaceTransition",
    "TokenizerModule",
    "action_size_from_spec",
    "make_compas_world_model",
]
