"""torchrl_compas: COMPAS, an action-conditioned object-centric world model, as TorchRL components.

The public entry points::

    from torchrl_compas import COMPASConfig, make_compas_world_model, COMPASLoss
"""

from __future__ import annotations

import os

# MuJoCo picks its OpenGL backend when it is first imported (torchrl imports it): render offscreen
# on CPU unless the user chose otherwise. TriFingerEnv also copes when mujoco came first.
os.environ.setdefault("MUJOCO_GL", "egl")

from torchrl_compas.config import (  # noqa: E402
    COMPASConfig,
    RewardHeadConfig,
    SlotEncoderConfig,
    TokenizerConfig,
    TransformerConfig,
)
from torchrl_compas.modules import COMPASKeys, COMPASWorldModel, make_compas_world_model  # noqa: E402
from torchrl_compas.objectives import COMPASLoss  # noqa: E402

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
