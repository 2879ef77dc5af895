"""Datasets: random-policy collection into on-disk replay buffers, and loading them."""

from __future__ import annotations

from torchrl_compas.data.collect import collect_dataset
from torchrl_compas.data.dataset import COMPASDataset, load_dataset, to_transitions
from torchrl_compas.data.integrity import CorruptDataset
from torchrl_compas.data.splits import SPLITS, split_path, split_seed

__all__ = [
    "COMPASDataset",
    "CorruptDataset",
    "SPLITS",
    "collect_dataset",
    "load_dataset",
    "split_path",
    "split_seed",
    "to_transitions",
]
