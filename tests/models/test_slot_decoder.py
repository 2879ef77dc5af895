from __future__ import annotations

import math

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


def test_without_positions_a_slot_predicts_the_same_distribution_everywhere():
    dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=5, hidden=16, positions=False)
    own = dec.slot_log_probs(torch.randn(2, 3, 8))  # [B, K, N, V]
    assert own.shape == (2, 3, 4, 5) and torch.allclose(own, own[:, :, :1].expand_as(own))
    assert dec.position_embedding is None


def test_without_positions_one_slot_for_two_kinds_of_token_costs_what_two_slots_do_not():
    """Tokens 0 and 1 in equal numbers: a slot that takes both cannot do better than log 2 nats a
    token; a slot for each can reach 0."""
    torch.manual_seed(0)
    tokens = torch.tensor([[0, 0, 1, 1]])
    one = torch.zeros(1, 2, 4)
    one[:, 0] = 1.0
    two = torch.nn.functional.one_hot(tokens, 2).transpose(1, 2).float()
    best = {}
    for name, masks in (("one", one), ("two", two)):
        dec = SlotMixtureDecoder(slot_dim=8, num_tokens=4, vocab_size=2, hidden=16, positions=False)
        slots = torch.randn(1, 2, 8, requires_grad=True)
        opt = torch.optim.Adam([slots, *dec.parameters()], lr=0.05)
        for _ in range(200):
            loss = torch.nn.functional.nll_loss(dec(slots, masks)[0], tokens[0])
            opt.zero_grad()
            loss.backward()
            opt.step()
        best[name] = loss.item()
    assert best["one"] == pytest.approx(math.log(2), abs=0.02) and best["two"] < 0.05
