from __future__ import annotations

import itertools
import math

import pytest
import torch

from torchrl_compas.metrics import (
    assignment,
    fg_ari,
    hits_at_k,
    hungarian_match,
    mean_reciprocal_rank,
    pairwise_cost,
    psnr,
    ranks,
    slot_distance_matrix,
)
from torchrl_compas.metrics.pixels import psnr_of_mean_mse


def _brute_force(t: torch.Tensor, q: torch.Tensor) -> float:
    k = t.shape[0]
    return min(
        sum(float((t[a] - q[perm[a]]).pow(2).mean()) for a in range(k)) for perm in itertools.permutations(range(k))
    )


@pytest.mark.parametrize("k", [1, 3, 5])
def test_hungarian_equals_brute_force(k):
    g = torch.Generator().manual_seed(k)
    t, q = (
        torch.randn(6, k, 4, generator=g, dtype=torch.float64),
        torch.randn(6, k, 4, generator=g, dtype=torch.float64),
    )
    dist, perm = hungarian_match(t, q)
    for b in range(6):
        assert float(dist[b]) == pytest.approx(_brute_force(t[b], q[b]), rel=1e-9)
        assert sorted(perm[b].tolist()) == list(range(k))
        assert float(dist[b]) == pytest.approx(float((t[b] - q[b, perm[b]]).pow(2).mean(-1).sum()), rel=1e-9)


def test_enumeration_and_scipy_agree():
    g = torch.Generator().manual_seed(0)
    cost = torch.rand(50, 6, 6, generator=g, dtype=torch.float64)
    a_tot, a_perm = assignment(cost, "enumerate")
    b_tot, b_perm = assignment(cost, "scipy")
    assert torch.allclose(a_tot, b_tot)
    assert torch.equal(a_perm, b_perm)  # unique optimum for random costs
    t, q = torch.randn(5, 9, 3, generator=g), torch.randn(5, 9, 3, generator=g)  # K = 9: scipy path
    d, _ = hungarian_match(t, q)
    assert torch.allclose(d, assignment(pairwise_cost(t, q), "scipy")[0])


def test_distance_matrix_and_slot_permutation_invariance():
    g = torch.Generator().manual_seed(1)
    targets, preds = torch.randn(12, 4, 8, generator=g), torch.randn(12, 4, 8, generator=g)
    d = slot_distance_matrix(targets, preds, chunk=5)
    assert d.shape == (12, 12)
    for i, j in [(0, 0), (3, 7), (11, 2)]:
        assert float(d[i, j]) == pytest.approx(_brute_force(targets[i], preds[j]), rel=1e-5)
    shuffled = torch.stack([p[torch.randperm(4, generator=g)] for p in preds])
    assert torch.allclose(slot_distance_matrix(targets, shuffled), d, atol=1e-5)


def test_perfect_predictions_rank_first():
    g = torch.Generator().manual_seed(2)
    targets = torch.randn(20, 5, 8, generator=g)
    d = slot_distance_matrix(targets, targets.clone())
    for ties in ("pessimistic", "optimistic"):
        assert hits_at_k(d, 1, ties) == 1.0 and mean_reciprocal_rank(d, ties) == 1.0


def test_collapsed_slots_under_both_tie_rules():
    constant = torch.ones(10, 5, 8)
    d = slot_distance_matrix(constant, constant.clone())
    assert hits_at_k(d, 1, "optimistic") == 1.0
    assert hits_at_k(d, 1, "pessimistic") <= 1 / 10
    assert torch.equal(ranks(d, "pessimistic"), torch.full((10,), 10))
    assert mean_reciprocal_rank(d, "pessimistic") == pytest.approx(0.1)


def test_ranks_known_answer_and_pools():
    d = torch.tensor([[0.5, 0.1, 0.9], [0.2, 0.2, 0.3], [0.1, 0.4, 0.0]])
    assert ranks(d, "pessimistic").tolist() == [2, 2, 1]
    assert ranks(d, "optimistic").tolist() == [2, 1, 1]
    assert hits_at_k(d, 2) == 1.0 and mean_reciprocal_rank(d) == pytest.approx((0.5 + 0.5 + 1) / 3)
    big = torch.rand(6, 6)
    pooled = ranks(big, pool_size=3)
    assert torch.equal(pooled, torch.cat([ranks(big[:3, :3]), ranks(big[3:, 3:])]))
    with pytest.raises(ValueError, match="ties must be 'pessimistic' or 'optimistic'"):
        ranks(d, "random")
    with pytest.raises(ValueError, match=r"pool_size must be in \[1, 3\]"):
        ranks(d, pool_size=4)


def test_fg_ari():
    true = torch.tensor([[[0, 1, 1], [2, 2, 0], [3, 3, 3]]])
    assert float(fg_ari(true, true)[0]) == pytest.approx(1.0)
    renamed = torch.tensor([[[7, 4, 4], [0, 0, 5], [2, 2, 2]]])  # background pixels may be anything
    assert float(fg_ari(true, renamed)[0]) == pytest.approx(1.0)
    one_segment = torch.zeros_like(true)
    assert float(fg_ari(true, one_segment)[0]) == pytest.approx(0.0)
    wrong = torch.tensor([[[0, 1, 2], [1, 3, 0], [2, 3, 1]]])
    assert float(fg_ari(true, wrong)[0]) < 0.2
    assert torch.isnan(fg_ari(torch.zeros_like(true), true)[0])


def test_psnr_known_answer():
    a = torch.zeros(1, 3, 4, 4)
    b = torch.full((1, 3, 4, 4), 0.1)
    assert float(psnr(b, a)[0]) == pytest.approx(20.0, rel=1e-5)  # MSE 0.01
    assert float(psnr(torch.full((1, 3, 2, 2), 255, dtype=torch.uint8), torch.ones(1, 3, 2, 2))[0]) > 90


def test_reports_take_the_psnr_of_the_mean_mse():
    """One identical frame must not lift the reported PSNR: before, the per-image mean counted it
    as 100 dB (the copy baseline showed 46.9 dB beside an MSE of 0.0104, i.e. 19.8 dB)."""

    target = torch.zeros(4, 3, 4, 4)
    pred = target.clone()
    pred[1:] += 0.2  # MSE 0, 0.04, 0.04, 0.04: mean 0.03
    assert psnr_of_mean_mse(pred, target) == pytest.approx(10 * math.log10(1 / 0.03), rel=1e-6)  # 15.23 dB
    assert float(psnr(pred, target).mean()) == pytest.approx((100 + 3 * 10 * math.log10(25)) / 4, rel=1e-5)
