"""HITS@k and MRR over a target x prediction distance matrix (docs/design.md, "Evaluation protocol")."""

from __future__ import annotations

from typing import Literal

import torch

Ties = Literal["pessimistic", "optimistic"]


def ranks(distances: torch.Tensor, ties: Ties = "pessimistic", pool_size: int | None = None) -> torch.Tensor:
    """Rank of the true prediction of every target.

    Args:
        distances: ``[P, P]``, entry ``(i, j)`` between target ``i`` and prediction ``j``; the true
            prediction of target ``i`` is prediction ``i``.
        ties: ``"pessimistic"`` (default): every other prediction at distance ``<=`` the true one
            ranks ahead, so a collapsed encoder (all distances equal) ranks last.
            ``"optimistic"`` (the public code's rule): only strictly closer ones rank ahead.
        pool_size: rank within consecutive pools of this many episodes (``P`` rounded down to a
            multiple of it); None: one pool of all ``P``.

    Returns:
        ``int64 [P']``, 1 = best.
    """
    if distances.ndim != 2 or distances.shape[0] != distances.shape[1]:
        raise ValueError(f"distances must be a square [P, P] matrix; got {list(distances.shape)}.")
    if ties not in ("pessimistic", "optimistic"):
        raise ValueError(f"ties must be 'pessimistic' or 'optimistic'; got {ties!r}.")
    p = distances.shape[0]
    if pool_size is not None:
        if not 1 <= pool_size <= p:
            raise ValueError(f"pool_size must be in [1, {p}]; got {pool_size}.")
        n = p // pool_size
        blocks = distances[: n * pool_size, : n * pool_size].reshape(n, pool_size, n, pool_size)
        blocks = blocks.diagonal(dim1=0, dim2=2).permute(2, 0, 1)  # [n, pool, pool]
        return torch.cat([ranks(b, ties) for b in blocks])
    true = distances.diagonal().unsqueeze(1)  # [P, 1]
    ahead = distances <= true if ties == "pessimistic" else distances < true
    ahead.fill_diagonal_(False)
    return 1 + ahead.sum(1)


def hits_at_k(distances: torch.Tensor, k: int = 1, ties: Ties = "pessimistic", pool_size: int | None = None) -> float:
    """Share of targets whose true prediction ranks in the top ``k`` (see :func:`ranks`)."""
    return float((ranks(distances, ties, pool_size) <= k).float().mean())


def mean_reciprocal_rank(distances: torch.Tensor, ties: Ties = "pessimistic", pool_size: int | None = None) -> float:
    """Mean of ``1 / rank`` of the true predictions (see :func:`ranks`)."""
    return float((1.0 / ranks(distances, ties, pool_size).double()).mean())
