"""Datasets: random-policy collection into on-disk replay buffers, and loading them."""

from __future__ import annotations

from torchrl_compas.data.collect import SPLITS, collect_dataset
from torchrl_compas.data.dataset import COMPASDataset, load_dataset, to_transitions

__all__ = ["COMPASDataset", "SPLITS", "collect_dataset", "load_dataset", "to_transitions"]
