"""recipes/plot.py: ``curves`` (logged scalars, PNG) and ``quality`` (time to quality, SVG + JSON)."""

from __future__ import annotations

import importlib.util
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[2]


def _plot():
    spec = importlib.util.spec_from_file_location("plot_recipe", ROOT / "recipes" / "plot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _log(run, tag, rows):
    path = run / "logs" / "scalars" / f"{tag}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{s},{v}\n" for s, v in rows))


def _run(tmp, name, preset, rows):
    """A run folder as recipes/train.py leaves it with validation.curve_horizons=[5]:
    ``rows`` of (step, training minutes, model HITS@1, copy HITS@1)."""
    run = tmp / name
    _log(run, "val/train_minutes", [(s, m) for s, m, _, _ in rows])
    _log(run, "val/hits_at_1_h5", [(s, h) for s, _, h, _ in rows])
    _log(run, "val/copy_hits_at_1_h5", [(s, c) for s, _, _, c in rows])
    _log(run, "val/hits_at_1", [(s, h) for s, _, h, _ in rows])
    (run / "config.yaml").write_text(
        yaml.safe_dump({"model": {"preset": preset}, "validation": {"ties": "pessimistic"}})
    )
    return run


def _texts(svg: Path) -> list[str]:
    return ["".join(t.itertext()) for t in ET.parse(svg).iter("{http://www.w3.org/2000/svg}text")]


def test_quality_writes_the_points_and_redraws_them_to_the_same_bytes(tmp_path):
    compas = _run(tmp_path, "compas", "small", [(100, 1.5, 0.25, 0.5), (200, 3.0, 0.75, 0.5)])
    cswm = _run(tmp_path, "cswm", "cswm", [(300, 6.0, 1.0, 0.5)])  # one validation: a marker
    out = tmp_path / "docs" / "q.svg"
    _plot().main(["quality", str(compas), str(cswm), "--horizon", "5", "--out", str(out)])
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["horizon"] == 5 and saved["ties"] == "pessimistic"
    assert saved["runs"][str(compas)] == {"label": "COMPAS (small)", "steps": [100, 200], "minutes": [1.5, 3.0],
                                          "model": [0.25, 0.75], "copy": [0.5, 0.5]}  # fmt: skip
    assert saved["runs"][str(cswm)]["label"] == "C-SWM"
    texts = _texts(out)
    assert "5-step HITS@1 vs training time (ties pessimistic)" in texts
    assert {"COMPAS (small)", "copy (COMPAS (small) encoder)", "C-SWM", "copy (C-SWM encoder)"} <= set(texts)
    assert {"training minutes", "HITS@1 at 5 steps"} <= set(texts)
    again = tmp_path / "again.svg"
    _plot().main(["quality", "--points", str(out.with_suffix(".json")), "--out", str(again)])
    assert again.read_bytes() == out.read_bytes()  # the JSON holds everything the chart shows
    assert not again.with_suffix(".json").exists()  # a redraw writes no points
    drawn = out.read_bytes()
    with pytest.raises(SystemExit, match=r"q\.svg, .*q\.json already exists: pass --overwrite"):
        _plot().main(["quality", str(compas), "--horizon", "5", "--out", str(out)])
    assert out.read_bytes() == drawn
    _plot().main(["quality", str(compas), "--horizon", "5", "--out", str(out), "--overwrite"])
    assert out.read_bytes() != drawn  # one run now


def test_quality_labels_and_argument_errors(tmp_path, capsys):
    run = _run(tmp_path, "a", "small", [(100, 1.5, 0.25, 0.5)])
    out = tmp_path / "q.svg"
    _plot().main(["quality", str(run), "--labels", "mine", "--title", "T", "--out", str(out)])
    assert {"mine", "copy (mine encoder)", "T"} <= set(_texts(out))
    for argv, message in [
        (["quality", str(run), "--labels", "x", "y"], "one name per run: 1 runs, 2 labels"),
        (["quality"], "run folders or --points"),
        (["quality", "--points", str(out.with_suffix(".json")), "--horizon", "10"], "holds horizon 5"),
    ]:
        with pytest.raises(SystemExit):
            _plot().main(argv)
        assert message in capsys.readouterr().err


def test_curves_writes_into_the_run_and_names_a_missing_tag(tmp_path, capsys):
    run = _run(tmp_path, "a", "small", [(100, 1.5, 0.25, 0.5)])
    _log(run, "train/loss_next_tokens", [(1, 2.0), (2, 1.0)])
    _plot().main(["curves", str(run), "--tags", "train/loss_next_tokens", "val/hits_at_1"])
    assert (run / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # one run: RUN/curves.png
    assert "curves: " + str(run / "curves.png") in capsys.readouterr().out
    with pytest.raises(SystemExit, match=r"No run logged 'train/loss_reconstruction' .*val/train_minutes\."):
        _plot().main(["curves", str(run)])  # the default tags include the dVAE's loss
    with pytest.raises(SystemExit, match="no CSV logs"):
        _plot().main(["curves", str(tmp_path / "empty")])
    drawn = (run / "curves.png").read_bytes()
    with pytest.raises(SystemExit, match=r"curves\.png already exists: pass --overwrite"):
        _plot().main(["curves", str(run), "--tags", "val/hits_at_1"])
    assert (run / "curves.png").read_bytes() == drawn
    _plot().main(["curves", str(run), "--tags", "val/hits_at_1", "--overwrite"])
    assert (run / "curves.png").read_bytes() != drawn
