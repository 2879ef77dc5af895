"""TorchRL losses."""

from __future__ import annotations

from torchrl_compas.objectives.compas_loss import COMPASLoss

__all__ = ["COMPASLoss"]
