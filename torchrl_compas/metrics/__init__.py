"""Evaluation metrics, defined once (docs/design.md, "Evaluation protocol"): matched slot distances,
ranking, pixels, binding, diagnostics. Numbers only: tables and pictures are :mod:`torchrl_compas.report`'s."""

from __future__ import annotations

from torchrl_compas.metrics.evaluate import draw_starts, evaluate
from torchrl_compas.metrics.matching import assignment, hungarian_match, pairwise_cost, slot_distance_matrix
from torchrl_compas.metrics.pixels import fg_ari, mse, psnr
from torchrl_compas.metrics.ranking import hits_at_k, mean_reciprocal_rank, ranks

__all__ = [
    "assignment",
    "draw_starts",
    "evaluate",
    "fg_ari",
    "hits_at_k",
    "hungarian_match",
    "mean_reciprocal_rank",
    "mse",
    "pairwise_cost",
    "psnr",
    "ranks",
    "slot_distance_matrix",
]
