"""compas-export (recipes/export.py): the refusals that come before anything is written."""

from __future__ import annotations

import os
import sys

import pytest

from torchrl_compas.cli import export
from torchrl_compas.training.runs import lock_run_dir


def test_an_export_into_a_folder_another_process_holds_is_refused_and_leaves_nothing(tmp_path, monkeypatch):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")  # never read: the refusal comes first
    held = lock_run_dir(tmp_path / "out")  # another export (or a training) writing there
    monkeypatch.setattr(sys, "argv", ["export.py", str(run), str(tmp_path / "out")])
    with pytest.raises(SystemExit, match=rf"Another process \(pid {os.getpid()}\) is running in .*out"):
        export.main()
    held.close()
    (tmp_path / "out" / ".lock").unlink()
    (tmp_path / "out" / "config.json").write_text("{}")  # an earlier export
    with pytest.raises(SystemExit, match=r"already holds an export \(config\.json\): pick another OUT"):
        export.main()
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["config.json"]  # no lock file left behind
