"""compas-evaluate (recipes/evaluate.py): the refusals that come before any evaluation."""

from __future__ import annotations

import sys

import pytest

from torchrl_compas.cli import evaluate


def _main(monkeypatch, *argv):
    monkeypatch.setattr(sys, "argv", ["evaluate.py", *map(str, argv)])
    monkeypatch.setattr(evaluate, "load_run", lambda *a, **k: pytest.fail("refused before any run is loaded"))
    evaluate.main()


def test_the_mean_of_several_runs_needs_a_folder_of_its_own(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    with pytest.raises(SystemExit, match="Several runs: name the folder for their mean with --out"):
        _main(monkeypatch, a, b)
    a.mkdir()
    (a / "checkpoint.pt").write_bytes(b"")
    with pytest.raises(SystemExit, match=r"holds a run or an exported model \(checkpoint\.pt\)"):
        _main(monkeypatch, a, b, "--out", a)  # the mean would replace run a's own metrics.json
    mean = tmp_path / "mean"
    mean.mkdir()
    (mean / "metrics.json").write_text("{}")
    with pytest.raises(SystemExit, match=r"already holds a report \(metrics\.json\): pass --overwrite"):
        _main(monkeypatch, a, b, "--out", mean)
    assert (mean / "metrics.json").read_text() == "{}"
