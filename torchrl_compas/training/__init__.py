"""Helpers of the training recipe (recipes/train.py): config schema, schedules, run folders,
data parallelism."""

from __future__ import annotations

from torchrl_compas.io.checkpoint import load_checkpoint, save_checkpoint
from torchrl_compas.training.config import TrainConfig, model_config
from torchrl_compas.training.schedules import cosine_tau, linear_warmup

__all__ = ["TrainConfig", "cosine_tau", "linear_warmup", "load_checkpoint", "model_config", "save_checkpoint"]
