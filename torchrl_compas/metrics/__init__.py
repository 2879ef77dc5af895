"""Evaluation metrics, defined once (docs/design.md, "Evaluation protocol"): matched slot distances, ranking, pixels."""

from __future__ import annotations

from torchrl_compas.metrics.evaluate import draw_starts, evaluate
from torchrl_compas.metrics.matching import assignment, hungarian_match, pairwise_cost, slot_distance_matrix
from torchrl_compas.metrics.pixels import fg_ari, mse, psnr
from torchrl_compas.metrics.ranking import hits_at_k, mean_reciprocal_rank, ranks
from torchrl_compas.metrics.report import aggregate, comparison_table, markdown_table, write_evaluation

__all__ = [
    "aggregate",
    "comparison_table",
    "markdown_table",
    "write_evaluation",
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
