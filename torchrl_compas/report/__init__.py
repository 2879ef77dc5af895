"""What a run shows: tables and reports of evaluations (:mod:`~torchrl_compas.report.evaluation`),
figures (:mod:`~torchrl_compas.report.figures`), images and GIFs (:mod:`~torchrl_compas.report.images`),
and the run logs they read (:mod:`~torchrl_compas.report.logs`). Above :mod:`torchrl_compas.metrics`,
which computes the numbers."""

from __future__ import annotations

from torchrl_compas.report.evaluation import aggregate, comparison_table, markdown_table, write_evaluation

__all__ = ["aggregate", "comparison_table", "markdown_table", "write_evaluation"]
