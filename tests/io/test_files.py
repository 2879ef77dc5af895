"""torchrl_compas.io.files: outputs written whole or not at all, never through a symbolic link."""

from __future__ import annotations

import errno

import pytest
import torch

from torchrl_compas.io.checkpoint import save_checkpoint
from torchrl_compas.io.files import atomic_output, write_text
from torchrl_compas.report.images import save_png


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_write_replaces_the_file_whole_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "deep" / "report.md"
    write_text(target, "first\n")
    write_text(target, "second\n")
    assert target.read_text() == "second\n" and _leftovers(target.parent) == []


def test_a_writer_that_fails_leaves_the_earlier_file_and_no_partial_one(tmp_path):
    target = write_text(tmp_path / "metrics.json", "{}")
    with pytest.raises(ZeroDivisionError), atomic_output(target) as tmp:
        tmp.write_text('{"half": ')
        _ = 1 / 0
    assert target.read_text() == "{}" and _leftovers(tmp_path) == []


def test_a_full_disk_names_the_file_and_the_free_space(tmp_path):
    target = write_text(tmp_path / "figure.png", "old")
    with pytest.raises(OSError, match=r"Could not write '.*figure\.png' .*It needs about 0\.0 MB; [\d.]+ MB are free"):
        with atomic_output(target, need_bytes=10) as tmp:
            tmp.write_bytes(b"part")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert target.read_text() == "old" and _leftovers(tmp_path) == []


def test_a_symlink_in_the_output_folder_is_refused_and_its_target_kept(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    out = tmp_path / "out"
    out.mkdir()
    for name in ("README.md", "slot_masks.png", "checkpoint.pt"):
        (out / name).symlink_to(precious)
    with pytest.raises(FileExistsError, match=r"README\.md' is a symbolic link .*never written through links"):
        write_text(out / "README.md", "a model card")
    with pytest.raises(FileExistsError, match="symbolic link"):
        save_png(out / "slot_masks.png", torch.zeros(4, 4, 3, dtype=torch.uint8))
    with pytest.raises(FileExistsError, match="symbolic link"):
        save_checkpoint(out / "checkpoint.pt", {"step": 1})
    assert precious.read_text() == "keep me" and _leftovers(out) == []
