"""C-SWM baselines through the same recipes: train.py model=cswm*, evaluate.py, compare.py."""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest
import torch

from tests import preloaded
from tests.recipes.test_train import NO_REPORT, ROOT, _args, _final_params, _run
from torchrl_compas.training.runs import checkpoint_identity

pytest.importorskip("hydra")


def _cswm(tmp, run, preset="cswm", *extra):
    return _args(
        tmp, run, f"model={preset}", "model.image_size=32", "model.hidden_dim=32", "optim.batch_size=8", *extra
    )


def _script(name, *args):
    cmd = [sys.executable, str(ROOT / "recipes" / name), *map(str, args)]
    return preloaded.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.mark.slow
def test_cswm_trains_resumes_and_reports(tmp_path):
    const = "optim.lr_schedule=constant"  # the resume below is simulated by a shorter first run
    res = _run(_cswm(tmp_path, "cswm", "cswm", const))
    assert res.returncode == 0, res.stderr[-3000:]
    run = tmp_path / "cswm"
    saved = torch.load(run / "checkpoint.pt", weights_only=True)
    assert saved["model_config"]["encoder"] == "small" and saved["model_config"]["action_binding"] == "per_object"
    assert saved["config"]["optim"]["warmup_steps"] == 200  # experiment=quick shrinks C-SWM's optimisation too
    for tag in ("train/loss_transition", "train/loss_negative", "train/energy_positive", "val/hits_at_1"):
        assert (run / "logs" / "scalars" / f"{tag}.csv").exists(), tag
    assert "### C-SWM on shapes" in res.stdout and "| C-SWM |" in res.stdout and "MSE" not in res.stdout
    assert (run / "metrics.json").exists() and (run / "slot_masks.png").exists() and not (run / "rollout.png").exists()

    first = _run(_cswm(tmp_path, "resumed", "cswm", "optim.max_steps=3", const, NO_REPORT))  # only its weights are read
    assert first.returncode == 0, first.stderr[-3000:]
    second = _run(_cswm(tmp_path, "resumed", "cswm", "resume=true", const, NO_REPORT))
    assert second.returncode == 0, second.stderr[-3000:]
    a, b = _final_params(run), _final_params(tmp_path / "resumed")
    for k in a:  # parameters and BatchNorm statistics
        assert torch.equal(a[k], b[k]), k

    res = _script("evaluate.py", run, "--distance", "flat", "--horizons", 1, 3)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "objects in their own order" in res.stdout and "| C-SWM |" in res.stdout
    # another protocol than training's: written beside the training-time report, never over it
    other = run / "eval" / "pool2-pessimistic-flat-seed0-h1_3" / "metrics.json"
    assert json.loads(other.read_text())["protocol"]["distance_rule"] == "flat"
    assert json.loads((run / "metrics.json").read_text())["protocol"]["distance_rule"] == "hungarian"


@pytest.mark.slow
def test_compare_tables_every_model_with_seeds(tmp_path):
    for run, extra in (("compas", ["model=tiny"]), ("soft", None), ("hard0", None), ("hard1", ["seed=1"])):
        args = (
            _args(tmp_path, run, *extra) if run == "compas" else _cswm(tmp_path, run, "cswm_" + run[:4], *(extra or []))
        )
        res = _run(args + ["validation.every=0"])
        assert res.returncode == 0, res.stderr[-3000:]
    runs = [tmp_path / r for r in ("compas", "soft", "hard0", "hard1")]
    res = _script("compare.py", *runs, "--horizons", 1, 3, "--cswm-distance", "flat", "--out", tmp_path / "cmp")
    assert res.returncode == 0, res.stderr[-3000:]
    table = (tmp_path / "cmp" / "compare.md").read_text()
    assert (
        "### 2D Shapes, eval split shapes-32px/eval-2x10-seed1 "
        "(runs: COMPAS (tiny) 1, C-SWM soft attention 1, C-SWM hard attention 2)" in table
    )
    rows = [line.split(" | ")[0] for line in table.splitlines() if line.startswith("| ") and "---" not in line][1:]
    assert rows == ["| COMPAS (tiny)", "| C-SWM soft attention", "| C-SWM hard attention",
                    "| copy baseline (COMPAS (tiny) encoder)", "| copy baseline (C-SWM soft attention encoder)",
                    "| copy baseline (C-SWM hard attention encoder)"]  # fmt: skip
    assert (
        "mean ± std over each model's runs" in table
        and "Hungarian-matched slots for COMPAS, objects in their own order" in table
    )
    hard = json.loads((tmp_path / "cmp" / "compare.json").read_text())["shapes/shapes-32px/eval-2x10-seed1"][
        "C-SWM hard attention"
    ]
    assert hard["protocol"]["runs"] == 2


@pytest.mark.slow
def test_reports_follow_the_checkpoint(tmp_path):

    spec = importlib.util.spec_from_file_location("compare_recipe", ROOT / "recipes" / "compare.py")
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    const = "optim.lr_schedule=constant"
    assert _run(_args(tmp_path, "run", "optim.max_steps=3", const)).returncode == 0
    run = tmp_path / "run"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["checkpoint"]["step"] == 3 and len(metrics["checkpoint"]["sha256"]) == 64
    protocol = {k: metrics["protocol"][k] for k in ("pool_size", "ties", "seed", "horizons", "distance_rule")}
    data = metrics["data"]  # the report names its split (relative to the data root) and its storage's checksums
    assert data["split"] == "shapes-32px/eval-2x10-seed1" and data["episodes"] == 2 and data["checksums"]
    assert compare._cached(run, protocol, checkpoint_identity(run), data) is not None  # the checkpoint's report
    other = {**data, "checksums": {k: "0" * 64 for k in data["checksums"]}}  # the same name, other episodes
    assert compare._cached(run, protocol, checkpoint_identity(run), other) is None
    # the run moves on without a final evaluation: its metrics.json now belongs to an older checkpoint
    res = _run(_args(tmp_path, "run", "resume=true", const, "validation.final_eval=false"))
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((run / "metrics.json").read_text())["checkpoint"]["step"] == 3
    assert compare._cached(run, protocol, checkpoint_identity(run), data) is None  # re-evaluated, not reused
    bad = _script("evaluate.py", run, "--horizons", 1, 200)
    assert bad.returncode != 0 and "horizons must be below 10" in bad.stderr


def test_compare_never_writes_among_a_runs_files_nor_over_an_earlier_report(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("compare_recipe", ROOT / "recipes" / "compare.py")
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    monkeypatch.setattr(compare, "load_run", lambda *a, **k: pytest.fail("refused before any run is loaded"))
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"")
    monkeypatch.setattr(sys, "argv", ["compare.py", str(run), "--out", str(run)])
    with pytest.raises(SystemExit, match=r"holds a run or an exported model \(checkpoint\.pt\)"):
        compare.main()
    (tmp_path / "cmp").mkdir()
    (tmp_path / "cmp" / "compare.md").write_text("an earlier table")
    monkeypatch.setattr(sys, "argv", ["compare.py", str(run), "--out", str(tmp_path / "cmp")])
    with pytest.raises(SystemExit, match=r"already holds a report \(compare\.md\): pass --overwrite"):
        compare.main()
    assert (tmp_path / "cmp" / "compare.md").read_text() == "an earlier table"
