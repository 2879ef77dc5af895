"""The on-disk layout of a dataset folder, written by :mod:`~torchrl_compas.data.collect` and read
by :mod:`~torchrl_compas.data.dataset`.

A dataset folder holds ``storage/`` (a ``LazyMemmapStorage``: one row per step) and
``metadata.json`` (how it was collected, its sizes and checksums, :data:`FORMAT_VERSION`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from torchrl_compas.io.files import write_text

METADATA = "metadata.json"
STORAGE = "storage"
FORMAT_VERSION = 1
"""The version of the layout; a reader refuses any other."""


def write_metadata(path: Path, metadata: dict[str, Any]) -> None:
    """Write ``path / metadata.json`` atomically (:func:`~torchrl_compas.io.files.write_text`)."""
    write_text(path / METADATA, json.dumps(metadata, indent=2))
