"""Nothing runs from a dataset folder, and nothing corrupt is read as data (issue 12, points 1-3)."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest
from tensordict import TensorDict

from tests import preloaded
from torchrl_compas.data import CorruptDataset, collect_dataset, load_dataset, split_path, split_seed
from torchrl_compas.data.integrity import check_storage, expected_files

ROOT = Path(__file__).resolve().parents[2]


class _WritesAMarker:
    """Unpickling this creates a file: the stand-in for arbitrary code."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture()
def shapes(tmp_path):
    return collect_dataset("shapes", tmp_path / "shapes", episodes=3, steps=6, seed=0, image_size=20, progress=False)


def test_a_pickle_in_the_storage_is_refused_unread(shapes, tmp_path):
    marker = tmp_path / "MARKER"
    data = TensorDict.load_memmap(shapes / "storage", allow_pickle=False).to_tensordict()
    data.set_non_tensor("note", _WritesAMarker(str(marker)))
    shutil.rmtree(shapes / "storage")
    data.memmap(shapes / "storage")  # tensordict pickles the non-tensor field next to the tensors
    assert any(p.suffix in (".pickle", ".pkl") for p in (shapes / "storage").rglob("*"))
    with pytest.raises(CorruptDataset, match=r"Unexpected file .*tensors only"):
        load_dataset(shapes)
    assert not marker.exists()


@pytest.mark.parametrize("name", ["pixels", "action"])
def test_a_truncated_storage_file_is_an_error_not_zeros(shapes, name):
    file = shapes / "storage" / f"{name}.memmap"
    full = file.stat().st_size
    with open(file, "r+b") as f:
        f.truncate(full // 3)
    with pytest.raises(CorruptDataset, match=rf"{name}.memmap' holds {full // 3} bytes but .* need {full}"):
        load_dataset(shapes)


def test_checksums_catch_a_flipped_byte(shapes):
    meta = json.loads((shapes / "metadata.json").read_text())
    assert set(meta["checksums"]) >= {"pixels.memmap", "action.memmap", "meta.json", "next/reward.memmap"}
    file = shapes / "storage" / "pixels.memmap"
    raw = bytearray(file.read_bytes())
    raw[100] ^= 0xFF  # same size: only the checksum can tell
    file.write_bytes(bytes(raw))
    load_dataset(shapes)  # sizes still match
    with pytest.raises(CorruptDataset, match=r"1 file\(s\) .* differ from their checksums.*pixels.memmap"):
        load_dataset(shapes, verify=True)


def test_metadata_must_describe_the_storage(shapes):
    meta = json.loads((shapes / "metadata.json").read_text())
    (shapes / "metadata.json").write_text(json.dumps({**meta, "image_size": 64}))
    with pytest.raises(CorruptDataset, match=r"says image_size 64, but the stored frames are \[20, 20\]"):
        load_dataset(shapes)
    (shapes / "metadata.json").write_text(json.dumps({**meta, "episodes": 2, "steps": 9}))
    with pytest.raises(CorruptDataset, match=r"does not hold 2 episodes of 9 steps in order"):
        load_dataset(shapes)
    (shapes / "metadata.json").write_text(json.dumps({**meta, "episodes": 4}))
    with pytest.raises(CorruptDataset, match=r"18 rows for 24 expected"):
        load_dataset(shapes)


def test_expected_files_follow_shapes_and_dtypes(shapes):
    sizes = expected_files(shapes / "storage")
    assert sizes["pixels.memmap"] == 18 * 3 * 20 * 20 and sizes["action.memmap"] == 18 * 20  # bool one-hot
    assert sizes["episode.memmap"] == 18 * 8 and sizes["next/reward.memmap"] == 18 * 4
    check_storage(shapes / "storage")


def test_a_failed_collection_leaves_no_folder(tmp_path):
    with pytest.raises(ValueError, match=r"image_size must be a multiple of 4"):
        collect_dataset("shapes", tmp_path / "bad", episodes=1, steps=5, image_size=30, progress=False)
    assert not (tmp_path / "bad").exists()


def test_one_name_per_split_and_the_collect_recipe_writes_it(tmp_path):
    assert split_seed("train", 1) == 2 and split_seed("eval", 1) == 3
    with pytest.raises(ValueError, match=r"split must be one of"):
        split_seed("test")
    cmd = [sys.executable, str(ROOT / "recipes" / "collect.py"), "--env", "shapes", "--split", "eval", "--root",
           str(tmp_path), "--image-size", "20", "--episodes", "2", "--steps", "5", "--workers", "1"]  # fmt: skip
    res = preloaded.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    path = split_path(tmp_path, "shapes", "eval", image_size=20, episodes=2, steps=5, seed=1)
    assert path == tmp_path / "shapes-20px" / "eval-2x5-seed1"
    assert load_dataset(path).metadata["seed"] == 1
    ok = preloaded.run([*cmd, "--verify"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert ok.returncode == 0 and "checksums match" in ok.stderr, ok.stderr[-2000:]
    with open(path / "storage" / "step.memmap", "r+b") as f:
        f.seek(8)
        f.write(b"\x07")
    bad = preloaded.run([*cmd, "--verify"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode != 0 and "differ from their checksums" in bad.stderr
