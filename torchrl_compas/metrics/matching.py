"""Hungarian-matched slot distances (docs/design.md, "Evaluation protocol").

Dimensions: P pool (episodes), B batch, K slots, D slot width.

The distance between a set of target slots ``T [K, D]`` and predicted slots ``Q [K, D]`` is the
minimum over assignments pi of ``sum_k mean_d (T[k, d] - Q[pi(k), d])^2``: slot attention has no
slot order, so slots are matched before they are compared.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import torch
from scipy.optimize import linear_sum_assignment

ENUMERATE_MAX_K = 7
"""Up to this many slots the exact assignment enumerates all K! permutations in torch (a matmul
against a permutation indicator matrix); above it, scipy's ``linear_sum_assignment``."""


def pairwise_cost(targets: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
    """Slot-to-slot costs ``[..., K, K]``: ``cost[..., a, b] = mean_d (T[..., a, d] - Q[..., b, d])^2``.

    Args:
        targets: ``[..., K, D]``.
        predictions: ``[..., K, D]`` (broadcast against ``targets``).
    """
    d = targets.shape[-1]
    t2 = targets.pow(2).sum(-1, keepdim=True)  # [..., K, 1]
    q2 = predictions.pow(2).sum(-1).unsqueeze(-2)  # [..., 1, K]
    cross = targets @ predictions.transpose(-1, -2)
    return (t2 + q2 - 2 * cross).clamp_min_(0) / d


@lru_cache(maxsize=8)
def _permutations(k: int, device: str) -> tuple[torch.Tensor, torch.Tensor]:
    perms = torch.tensor(list(itertools.permutations(range(k))), device=device)  # [K!, K]
    indicator = torch.zeros(k * k, perms.shape[0], device=device)
    flat = torch.arange(k, device=device) * k + perms  # [K!, K]: a * K + pi(a)
    indicator.scatter_(0, flat.t(), 1.0)
    return perms, indicator


def assignment(cost: torch.Tensor, method: str = "auto") -> tuple[torch.Tensor, torch.Tensor]:
    """Exact minimum-cost assignment of a batch of square cost matrices.

    Args:
        cost: ``[M, K, K]``.
        method: ``"auto"`` (enumeration up to :data:`ENUMERATE_MAX_K` slots, scipy above),
            ``"enumerate"`` or ``"scipy"``.

    Returns:
        ``(total [M], permutation int64 [M, K])`` with ``total[m] = sum_a cost[m, a, permutation[m, a]]``.
    """
    if method not in ("auto", "enumerate", "scipy"):
        raise ValueError(f"method must be 'auto', 'enumerate' or 'scipy'; got {method!r}.")
    m, k, _ = cost.shape
    if method == "enumerate" or (method == "auto" and k <= ENUMERATE_MAX_K):
        if k > 10:
            raise ValueError(f"enumerating {k}! permutations is not feasible; use method='scipy'.")
        perms, indicator = _permutations(k, str(cost.device))
        totals = cost.reshape(m, k * k) @ indicator.to(cost.dtype)  # [M, K!]
        best = totals.argmin(-1)
        return totals.gather(1, best[:, None])[:, 0], perms[best]
    c = cost.detach().cpu().double().numpy()
    perm = torch.stack([torch.as_tensor(linear_sum_assignment(ci)[1]) for ci in c]).to(cost.device)
    return cost.gather(2, perm[:, :, None])[:, :, 0].sum(-1), perm


def hungarian_match(
    targets: torch.Tensor, predictions: torch.Tensor, method: str = "auto"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Match predicted slots to target slots, batched.

    Args:
        targets: ``[B, K, D]``.
        predictions: ``[B, K, D]``.
        method: see :func:`assignment`.

    Returns:
        ``(distance [B], assignment int64 [B, K])``: ``predictions[b, assignment[b, k]]`` is
        matched to ``targets[b, k]``; ``distance`` is the matched sum of per-slot mean squared
        differences.
    """
    if targets.shape != predictions.shape or targets.ndim != 3:
        raise ValueError(
            f"targets and predictions must both be [B, K, D]; got {list(targets.shape)} and {list(predictions.shape)}."
        )
    return assignment(pairwise_cost(targets, predictions), method)


def slot_distance_matrix(
    targets: torch.Tensor, predictions: torch.Tensor, *, chunk: int = 64, method: str = "auto"
) -> torch.Tensor:
    """Hungarian-matched distances between every target and every prediction.

    Args:
        targets: ``[P, K, D]`` (e.g. encoded real frames at step s + k).
        predictions: ``[P, K, D]`` (the rolled-out predictions).
        chunk: targets per block (bounds memory to ``chunk * P * K * K`` costs).
        method: see :func:`assignment`.

    Returns:
        ``[P, P]``: entry ``(i, j)`` compares target ``i`` with prediction ``j``.
    """
    if targets.ndim != 3 or targets.shape != predictions.shape:
        raise ValueError(
            f"targets and predictions must both be [P, K, D]; got {list(targets.shape)} and {list(predictions.shape)}."
        )
    p, k, _ = targets.shape
    out = torch.empty(p, p, dtype=targets.dtype, device=targets.device)
    for start in range(0, p, chunk):
        cost = pairwise_cost(targets[start : start + chunk, None], predictions[None])  # [c, P, K, K]
        c = cost.shape[0]
        out[start : start + c] = assignment(cost.reshape(c * p, k, k), method)[0].view(c, p)
    return out
