"""A per-slot token decoder mixed by the slot masks (not in the paper).

COMPAS's autoregressive decoder reads all the slots at once through cross-attention, so nothing in
its loss asks a slot to describe one part of the frame: one slot can hold the background and most
objects while the decoder still predicts every token. This decoder predicts each token from one
slot at a time, the slots' predictions mixed by the slot-attention masks (Slot Attention's
spatial-broadcast mixture, Locatello et al. 2020, on dVAE tokens): a slot must be able to describe
the tokens it takes on its own, which is what binding means.

Dimensions: B batch, K slots, D slot width, N tokens, V vocabulary.
"""

from __future__ import annotations

import torch
from torch import nn


class SlotMixtureDecoder(nn.Module):
    """Slots and their masks to log-probabilities of the frame's tokens.

    Each slot is broadcast to every token position, a learned position embedding is added, and an
    MLP gives logits over the vocabulary: ``p_k(z_n | slot_k)``. The frame's distribution is the
    mixture ``p(z_n) = sum_k m[k, n] p_k(z_n)`` with the slot-attention masks ``m`` (softmax over
    slots) as weights, so the loss reaches both the slots and the masks.

    With ``positions=False`` a slot's prediction does not depend on where the token is: each
    slot predicts one distribution over the vocabulary for all the tokens it takes, so a slot
    that holds two kinds of token (the background and an object, or two objects) pays for it,
    and the loss is lowest when each slot takes tokens that look alike. With positions (a
    spatial-broadcast decoder), one slot can describe several objects at their positions.

    Args:
        slot_dim: ``D``.
        num_tokens: ``N``.
        vocab_size: ``V``.
        hidden: width of the MLP's two hidden layers.
        positions: add a learned position embedding to the broadcast slot (a spatial-broadcast
            decoder), or predict from the slot alone.

    Examples:
        >>> dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=5, hidden=16)
        >>> masks = torch.softmax(torch.randn(2, 3, 4), dim=1)  # [B, K, N], softmax over slots
        >>> log_p = dec(torch.randn(2, 3, 8), masks)
        >>> tuple(log_p.shape), bool(torch.allclose(log_p.exp().sum(-1), torch.ones(2, 4)))
        ((2, 4, 5), True)
    """

    def __init__(
        self, slot_dim: int, num_tokens: int, vocab_size: int, hidden: int = 128, positions: bool = True
    ) -> None:
        super().__init__()
        self.num_tokens = num_tokens
        self.position_embedding = (
            nn.Parameter(torch.randn(1, 1, num_tokens, slot_dim) * slot_dim**-0.5) if positions else None
        )
        self.mlp = nn.Sequential(
            nn.LayerNorm(slot_dim),
            nn.Linear(slot_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, vocab_size),
        )

    def slot_log_probs(self, slots: torch.Tensor) -> torch.Tensor:
        """Each slot's own prediction: ``slots [B, K, D]`` -> log-probabilities ``[B, K, N, V]``."""
        if self.position_embedding is None:  # one distribution per slot, the same at every position
            return self.mlp(slots).float().log_softmax(-1).unsqueeze(2).expand(-1, -1, self.num_tokens, -1)
        x = slots.unsqueeze(2) + self.position_embedding  # [B, K, N, D]
        return self.mlp(x).float().log_softmax(-1)

    def forward(self, slots: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """Mixture log-probabilities ``[B, N, V]`` of ``slots [B, K, D]`` weighted by
        ``masks [B, K, N]`` (non-negative, summing to 1 over K)."""
        if masks.shape[:2] != slots.shape[:2] or masks.shape[-1] != self.num_tokens:
            raise ValueError(
                f"masks must be [B, K, N] = [{slots.shape[0]}, {slots.shape[1]}, "
                f"{self.num_tokens}] for slots {list(slots.shape)}; got {list(masks.shape)}."
            )
        log_m = masks.float().clamp_min(1e-12).log().unsqueeze(-1)  # [B, K, N, 1]
        return torch.logsumexp(log_m + self.slot_log_probs(slots), dim=1)
