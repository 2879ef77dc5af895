from __future__ import annotations

import torch

from torchrl_compas.models import SlotRewardHead


def test_shape_and_permutation_invariance():
    head = SlotRewardHead(16, 8)
    slots = torch.randn(4, 5, 16)
    r = head(slots)
    assert r.shape == (4, 1)
    assert torch.allclose(head(slots[:, torch.randperm(5)]), r, atol=1e-6)
    assert head(slots[0]).shape == (1,)
