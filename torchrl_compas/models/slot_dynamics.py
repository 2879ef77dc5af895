"""Slot-space dynamics: a transformer over the slots plus one action token predicts the next slots.

Dimensions: B batch, K slots, D slot width, A action size, W width.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_compas.config import DynamicsConfig


class SlotDynamics(nn.Module):
    """``(slots [B, K, D], action [B, A]) -> next slots [B, K, D]`` in one pass.

    The K slots and a projected action token go through a pre-LN transformer encoder (no
    positional embedding: slots are a set, so the output is equivariant to permuting them);
    the slot outputs give a residual update, ``next = slots + delta``.

    Examples:
        >>> net = SlotDynamics(DynamicsConfig(layers=1, heads=2, width=16), slot_dim=8, action_dim=3)
        >>> tuple(net(torch.randn(2, 4, 8), torch.eye(3)[:2]).shape)
        (2, 4, 8)
    """

    def __init__(self, cfg: DynamicsConfig, slot_dim: int, action_dim: int) -> None:
        super().__init__()
        w = cfg.width
        self.action_dim = action_dim
        self.slot_in = nn.Sequential(nn.LayerNorm(slot_dim), nn.Linear(slot_dim, w))
        self.action_in = nn.Sequential(nn.Linear(action_dim, w), nn.GELU(), nn.Linear(w, w))
        layer = nn.TransformerEncoderLayer(
            w, cfg.heads, 4 * w, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.out = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, slot_dim))
        nn.init.zeros_(self.out[1].weight)  # start as the identity (copy) transition
        nn.init.zeros_(self.out[1].bias)

    def forward(self, slots: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.slot_in(slots), self.action_in(action.to(slots.dtype)).unsqueeze(1)], dim=1)
        h = self.encoder(x)[:, : slots.shape[1]]
        return slots + self.out(h)
