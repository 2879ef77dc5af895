"""A small action-slot transformer with visible weights, shared by the transformer and decode tests."""

from __future__ import annotations

import torch

from torchrl_compas import TransformerConfig
from torchrl_compas.models import ActionSlotTransformer

CFG = TransformerConfig(layers=2, heads=2, width=32, mlp_ratio=2)
"""Vocabulary 32, 16 tokens, slot width 16, 6 actions (the sizes :func:`net` builds with)."""


def net(seed: int = 0) -> ActionSlotTransformer:
    """The transformer in eval mode, with larger weights than the init so that the logits depend
    visibly on every input."""
    torch.manual_seed(seed)
    model = ActionSlotTransformer(CFG, 32, 16, 16, 6)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    return model.eval()


def memory(model: ActionSlotTransformer, b: int = 3) -> torch.Tensor:
    """A memory ``[b, 4, 32]`` from random slots and the first ``b`` one-hot actions."""
    return model.memory(torch.randn(b, 3, 16), torch.eye(6)[:b])
