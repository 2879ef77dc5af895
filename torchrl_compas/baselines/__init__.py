"""Baselines of the COMPAS paper: C-SWM (Kipf et al., 2020) and its soft / hard action-attention
variants (Biza et al., 2022), as TorchRL components trained and evaluated like COMPAS.

    from torchrl_compas.baselines import CSWMConfig, CSWMLoss, make_cswm_world_model
    wm = make_cswm_world_model(CSWMConfig.pong(action_attention="soft"), OneHot(6))
"""

from __future__ import annotations

from torchrl_compas.baselines.config import CSWMConfig
from torchrl_compas.baselines.encoder import ObjectEncoder
from torchrl_compas.baselines.loss import CSWMLoss, energy, hinge_loss
from torchrl_compas.baselines.transition import ActionAttention, CSWMTransition, TransitionGNN
from torchrl_compas.baselines.world_model import (
    CSWMWorldModel,
    ObjectEncoderModule,
    make_cswm_world_model,
)

__all__ = [
    "ActionAttention",
    "CSWMConfig",
    "CSWMLoss",
    "CSWMTransition",
    "CSWMWorldModel",
    "ObjectEncoder",
    "ObjectEncoderModule",
    "TransitionGNN",
    "energy",
    "hinge_loss",
    "make_cswm_world_model",
]
