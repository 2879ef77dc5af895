"""Permutation-invariant reward head over slots.

Dimensions: B batch, K slots, D slot width, F hidden width.
"""

from __future__ import annotations

import torch
from torch import nn


class SlotRewardHead(nn.Module):
    """Attention pooling of the slots by a learned query, then an MLP to a scalar reward.

    The output does not depend on the order of the slots.

    Args:
        slot_dim: ``D``.
        hidden: ``F``.

    Examples:
        >>> head = SlotRewardHead(16, 8)
        >>> tuple(head(torch.randn(4, 3, 16)).shape)
        (4, 1)
    """

    def __init__(self, slot_dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(slot_dim)
        self.query = nn.Parameter(torch.randn(hidden) * hidden**-0.5)
        self.key = nn.Linear(slot_dim, hidden, bias=False)
        self.value = nn.Linear(slot_dim, hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        """``slots: [B, K, D]`` -> ``reward: [B, 1]``."""
        x = self.norm(slots)
        scores = (self.key(x) @ self.query) * self.query.shape[0] ** -0.5  # [B, K]
        pooled = (scores.softmax(dim=-1).unsqueeze(-1) * self.value(x)).sum(dim=-2)  # [B, F]
        return self.mlp(pooled)
