"""The on-disk layout of a dataset folder, written by :mod:`~torchrl_compas.data.collect` and read
by :mod:`~torchrl_compas.data.dataset`.

A dataset folder holds ``storage/`` (a ``LazyMemmapStorage``: one row per step) and
``metadata.json`` (how it was collected, its sizes and checksums, :data:`FORMAT_VERSION`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

METADATA = "metadata.json"
STORAGE = "storage"
FORMAT_VERSION = 1
"""The version of the layout; a reader refuses any other."""


def write_metadata(path: Path, metadata: dict[str, Any]) -> None:
    """Write ``path / metadata.json`` atomically (temporary file, then rename)."""
    tmp = path / (METADATA + ".tmp")
    tmp.write_text(json.dumps(metadata, indent=2))
    os.replace(tmp, path / METADATA)
