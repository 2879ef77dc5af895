from __future__ import annotations

import pytest
import torch

from torchrl_compas.models.slot_decoder import SlotMixtureDecoder


def test_one_hot_masks_give_each_tokens_slot_its_own_prediction():
    torch.manual_seed(0)
    dec = SlotMixtureDecoder(slot_dim=8, num_tokens=6, vocab_size=5, hidden=16)
    slots = torch.randn(2, 3, 8)
    owner = torch.randint(0, 3, (2, 6))
    masks = torch.nn.functional.one_hot(owner, 3).transpose(1, 2).float()  # [B, K, N]
    own = dec.slot_log_probs(slots)  # [B, K, N, V]
    expected = own.gather(1, owner[:, None, :, None].expand(-1, 1, -1, 5)).squeeze(1)
    assert torch.allclose(dec(slots, masks), expected, atol=1e-5)


def test_mixture_is_a_distribution_and_gradients_reach_slots_and_masks():
    dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=5, hidden=16)
    slots = torch.randn(2, 3, 8, requires_grad=True)
    logits = torch.randn(2, 3, 4, requires_grad=True)
    log_p = dec(slots, logits.softmax(1))
    assert torch.allclose(log_p.exp().sum(-1), torch.ones(2, 4), atol=1e-5)
    log_p[..., 0].sum().backward()
    assert slots.grad.abs().sum() > 0 and logits.grad.abs().sum() > 0


def test_a_slot_permutation_with_its_masks_changes_nothing():
    dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=5, hidden=16)
    slots, masks = torch.randn(2, 3, 8), torch.randn(2, 3, 4).softmax(1)
    perm = torch.tensor([2, 0, 1])
    assert torch.allclose(dec(slots, masks), dec(slots[:, perm], masks[:, perm]), atol=1e-5)


def test_mismatched_masks_are_refused():
    dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=5)
    with pytest.raises(ValueError, match=r"masks must be \[B, K, N\]"):
        dec(torch.randn(2, 3, 8), torch.rand(2, 3, 5))
