"""What a dataset's ``storage/`` folder must hold before anything reads it.

A storage folder is a tensordict memmap: one ``meta.json`` per (nested) tensordict naming the
shape and dtype of each entry, and one raw ``KEY.memmap`` file per tensor. Nothing else belongs
there: in particular no pickle, which tensordict would otherwise unpickle (run code) on load. A
``.memmap`` shorter than its shape says is read as zeros by a memory map, so sizes are checked
before loading; collection also records a SHA-256 per file, checked on demand.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

META = "meta.json"
_CHUNK = 1 << 22


class CorruptDataset(ValueError):
    """A dataset folder whose storage does not match what it declares."""


def _itemsize(dtype: str, where: Path) -> int:
    name = dtype.removeprefix("torch.")
    value = getattr(torch, name, None)
    if not isinstance(value, torch.dtype):
        raise CorruptDataset(f"{where} declares an unknown dtype {dtype!r}.")
    return value.itemsize


def expected_files(storage: str | Path) -> dict[str, int]:
    """``{relative path: size in bytes}`` of every tensor file the ``meta.json`` files of a
    storage folder declare (``numel * itemsize``)."""
    storage = Path(storage)
    out: dict[str, int] = {}

    def walk(folder: Path, prefix: str) -> None:
        meta_path = folder / META
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise CorruptDataset(f"Unreadable {meta_path}: {err}.") from err
        if not isinstance(meta, dict):
            raise CorruptDataset(f"{meta_path} is not a JSON object.")
        for key, entry in meta.items():
            if not isinstance(entry, dict):
                continue  # the tensordict's own "shape", "device", "_type"
            if entry.get("type") is not None and "dtype" not in entry:
                walk(folder / key, f"{prefix}{key}/")  # a nested tensordict
                continue
            if "shape" not in entry or "dtype" not in entry:
                raise CorruptDataset(f"{meta_path}: entry {key!r} is neither a tensor nor a tensordict ({entry}).")
            numel = 1
            for n in entry["shape"]:
                numel *= int(n)
            out[f"{prefix}{key}.memmap"] = numel * _itemsize(entry["dtype"], meta_path)

    walk(storage, "")
    return out


def check_storage(storage: str | Path) -> None:
    """Raise :class:`CorruptDataset` unless the folder holds exactly its declared tensor files,
    each of its declared size, plus ``meta.json`` files (no pickles, nothing else)."""
    storage = Path(storage)
    expected = expected_files(storage)
    for file in sorted(p for p in storage.rglob("*") if p.is_file()):
        rel = file.relative_to(storage).as_posix()
        if file.name != META and rel not in expected:
            raise CorruptDataset(
                f"Unexpected file {str(file)!r} in a dataset's storage: our datasets hold tensors only "
                f"(KEY.memmap and meta.json), so it is not loaded (a pickle there would run code). Remove "
                f"it, or collect the dataset again."
            )
    for rel, size in expected.items():
        file = storage / rel
        if not file.exists():
            raise CorruptDataset(f"Missing {str(file)!r} ({size} bytes declared). Collect the dataset again.")
        actual = file.stat().st_size
        if actual != size:
            raise CorruptDataset(
                f"{str(file)!r} holds {actual} bytes but its shape and dtype need {size} (a truncated copy?): "
                f"it would be read as zeros. Copy it again, or collect the dataset again."
            )


def file_sha256(path: str | Path) -> str:
    """SHA-256 hex of a file, read in chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def checksums(storage: str | Path) -> dict[str, str]:
    """``{relative path: SHA-256 hex}`` of every file of a storage folder."""
    storage = Path(storage)
    return {p.relative_to(storage).as_posix(): file_sha256(p) for p in sorted(storage.rglob("*")) if p.is_file()}


def verify_checksums(storage: str | Path, recorded: dict[str, str] | None) -> None:
    """Raise :class:`CorruptDataset` when a file's SHA-256 differs from the one recorded at
    collection (or when none was recorded)."""
    if not recorded:
        raise CorruptDataset(
            f"No checksums recorded for {str(storage)!r} (collected by an older version?): "
            "collect it again to verify it."
        )
    actual = checksums(storage)
    bad = sorted(k for k in set(recorded) | set(actual) if recorded.get(k) != actual.get(k))
    if bad:
        raise CorruptDataset(
            f"{len(bad)} file(s) of {str(storage)!r} differ from their checksums at collection: {', '.join(bad[:5])}"
            f"{' ...' if len(bad) > 5 else ''}. Copy them again, or collect the dataset again."
        )
