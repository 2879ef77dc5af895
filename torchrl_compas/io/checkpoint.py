"""Checkpoints: atomic writes, loadable with ``torch.load(weights_only=True)``."""

from __future__ import annotations

import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_compas.io.files import refuse_symlink

LATEST = "checkpoint.pt"
PREVIOUS = "checkpoint.prev.pt"
"""The checkpoint before :data:`LATEST`, kept until a later one has given a finite loss."""


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch RNG states as tensors and plain types (``weights_only``-safe)."""
    np_state = np.random.get_state()
    state = {
        "python": random.getstate(),
        "numpy": {
            "keys": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(
        ("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"])
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def state_bytes(state: Any) -> int:
    """Bytes of the tensors in a (nested) checkpoint state: about its size on disk."""
    if isinstance(state, torch.Tensor):
        return state.numel() * state.element_size()
    if isinstance(state, dict):
        return sum(state_bytes(v) for v in state.values())
    if isinstance(state, (list, tuple)):
        return sum(state_bytes(v) for v in state)
    return 0


def non_finite(state: Any, prefix: str = "") -> list[str]:
    """Names of the floating-point tensors of a (nested) state that hold a NaN or an inf (e.g.
    ``["optimizer.state.3.exp_avg_sq"]``); empty when the state is finite."""
    if isinstance(state, torch.Tensor):
        return [prefix.rstrip(".")] if state.is_floating_point() and not bool(torch.isfinite(state).all()) else []
    if isinstance(state, dict):
        return [n for k, v in state.items() for n in non_finite(v, f"{prefix}{k}.")]
    if isinstance(state, (list, tuple)):
        return [n for i, v in enumerate(state) for n in non_finite(v, f"{prefix}{i}.")]
    return []


def save_checkpoint(path: str | Path, state: dict[str, Any], keep_previous: bool = False) -> Path:
    """Write ``state`` to ``path`` atomically: a temporary file in the same folder, then a rename,
    so that a kill during the write leaves the previous checkpoint intact.

    Args:
        path: the checkpoint file.
        state: tensors and plain types (loadable with ``weights_only=True``).
        keep_previous: move the checkpoint already at ``path`` to :data:`PREVIOUS` beside it
            (after the new one is written), so one older checkpoint survives.

    Raises:
        FileExistsError: ``path`` (or its temporary name) is a symbolic link.
        OSError: the write failed (e.g. a full disk): the message names the file, the free space
            and the space needed; the previous checkpoint is left as it was.
    """
    path = refuse_symlink(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = refuse_symlink(path.with_name(path.name + ".tmp"))
    try:
        torch.save(state, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
    except (OSError, RuntimeError) as err:
        tmp.unlink(missing_ok=True)
        free = shutil.disk_usage(path.parent).free
        raise OSError(
            f"Could not write the checkpoint {str(path)!r} ({err}). It needs about {state_bytes(state) / 1e6:.1f} MB; "
            f"{free / 1e6:.1f} MB are free on that disk. The previous checkpoint (if any) is intact."
        ) from err
    if keep_previous and path.exists():
        os.replace(path, path.with_name(PREVIOUS))
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint without unpickling arbitrary objects (``weights_only=True``)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"No checkpoint at {str(path)!r}.")
    return torch.load(path, map_location=map_location, weights_only=True)
