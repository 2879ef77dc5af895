from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.data import OneHot

from tests import preloaded
from tests.recipes.test_train import _args, _run
from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import collect_dataset, split_path
from torchrl_compas.pretrained import load_pretrained
from torchrl_compas.training.runs import lock_run_dir

pytest.importorskip("hydra")

ROOT = Path(__file__).resolve().parents[2]


def _fit(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(ROOT / "recipes" / "fit_heads.py"), *args]
    return preloaded.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)


def test_fit_heads_on_rollouts_with_a_fresh_larger_slot_head_improves_the_rollouts_and_keeps_the_rest(tmp_path):
    trained = _run(_args(tmp_path, "run", "model.dynamics=slots", "validation.curve_horizons=[]"))
    assert trained.returncode == 0, trained.stderr[-3000:]
    run, out = tmp_path / "run", tmp_path / "heads"
    res = _fit(str(run), "--horizon", "3", "--steps", "60", "--batch-size", "16", "--lr", "3e-3",
               "--new-slot-head", "2", "32", "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads((out / "heads.json").read_text())
    assert report["horizon"] == 3 and report["fitted_episodes"] == 4
    before, after = report["before"]["rollouts"], report["after"]["rollouts"]
    assert set(after) == {"1", "3", "5"}
    for h in ("1", "3", "5"):  # the fresh head starts as the copy transition
        assert before[h]["slots_vs_copy"] == pytest.approx(1.0, abs=1e-6)
    assert after["3"]["slots_vs_copy"] < 0.99
    assert "3 steps: slots" in res.stdout
    model = load_pretrained(out)  # the run folder describes its new head
    assert len(model.slot_dynamics.dynamics.encoder.layers) == 2
    assert model.slot_dynamics.dynamics.slot_in[1].out_features == 32
    old, new = load_pretrained(run).state_dict(), model.state_dict()
    head = {n for n, _ in model.named_parameters() if n.startswith("module.0.")}
    assert head and all(torch.equal(old[k], new[k]) for k in new if k not in head and not k.startswith("module.1."))
    # a folder that holds a run is never replaced unasked: neither the heads just written nor a training run
    written = (out / "checkpoint.pt").read_bytes()
    again = _fit(str(run), "--steps", "1", "--out", str(out))
    assert again.returncode != 0 and "already holds a run" in again.stderr and "--overwrite" in again.stderr
    trained_bytes = (run / "checkpoint.pt").read_bytes()
    onto_run = _fit(str(out), "--steps", "1", "--out", str(run))
    assert onto_run.returncode != 0 and "already holds a run (checkpoint.pt" in onto_run.stderr
    assert (out / "checkpoint.pt").read_bytes() == written and (run / "checkpoint.pt").read_bytes() == trained_bytes
    replaced = _fit(str(run), "--steps", "1", "--batch-size", "4", "--out", str(out), "--overwrite")
    assert replaced.returncode == 0, replaced.stderr[-3000:]
    assert json.loads((out / "heads.json").read_text())["fitted_episodes"] == 4
    # an exported run refits like the run itself, into a run folder of its own
    export = tmp_path / "export"
    exported = preloaded.run([sys.executable, str(ROOT / "recipes" / "export.py"), str(run), str(export)],
                              capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert exported.returncode == 0, exported.stderr[-3000:]
    refit = _fit(str(export), "--steps", "1", "--batch-size", "4", "--out", str(tmp_path / "from-export"))
    assert refit.returncode == 0, refit.stderr[-3000:]
    saved = torch.load(tmp_path / "from-export" / "checkpoint.pt", weights_only=True)
    assert saved["step"] == 6 and saved["command"][-1].endswith("--out " + str(tmp_path / "from-export"))
    assert saved["command"][0].startswith("python recipes/train.py")
    into_export = _fit(str(run), "--steps", "1", "--out", str(export), "--overwrite")  # an export is not a run
    assert into_export.returncode != 0 and "holds an exported model (model.safetensors" in into_export.stderr
    assert (export / "model.safetensors").is_file() and not (export / "checkpoint.pt").exists()
    pong = collect_dataset("pong", tmp_path / "pong", episodes=1, steps=10, image_size=32, progress=False)
    other = _fit(str(run), "--steps", "1", "--out", str(tmp_path / "h2"), "--extra-train", str(pong))
    assert other.returncode != 0 and "holds pong data" in other.stderr and "trained on shapes" in other.stderr
    bad = _fit(str(run), "--horizon", "0")
    assert bad.returncode != 0 and "--horizon" in bad.stderr
    odd = _fit(str(run), "--new-slot-head", "2", "31", "--steps", "1")  # 31 does not split into the tiny head's 2 heads
    assert odd.returncode != 0 and "--new-slot-head 2 31" in odd.stderr and "divisible" in odd.stderr


def _recipe(name: str):
    """``recipes/NAME.py`` imported as a module (its ``main`` reads ``sys.argv``)."""
    spec = importlib.util.spec_from_file_location(f"{name}_recipe", ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _main(module, monkeypatch, *argv):
    monkeypatch.setattr(sys, "argv", ["fit_heads.py", *map(str, argv)])
    module.main()


def test_fit_heads_refuses_meaningless_settings_before_loading_anything(tmp_path, monkeypatch):
    fh = _recipe("fit_heads")
    monkeypatch.setattr(fh, "load_trained", lambda *a, **k: pytest.fail("refused before the run is loaded"))
    run = tmp_path / "run"
    for argv, message in [
        (["--lr", "inf"], r"--lr a finite number > 0; got 60, 256, 1, inf"),  # saved NaN heads with exit 0
        (["--lr", "0"], r"--lr a finite number > 0; got 60, 256, 1, 0\.0"),
        (["--max-abs-reward", "-1"], r"--max-abs-reward must be a finite number > 0; got -1\.0"),  # kept 0 episodes
        (["--max-abs-reward", "nan"], r"--max-abs-reward must be a finite number > 0; got nan"),
    ]:
        with pytest.raises(SystemExit, match=message):
            _main(fh, monkeypatch, run, "--steps", "60", *argv)
    assert not list(tmp_path.iterdir())


def _fake_run(fh, monkeypatch, tmp_path):
    """``load_trained`` stubbed with a tiny model and a config whose splits live in ``tmp_path/data``."""
    env = {"name": "shapes", "data_root": str(tmp_path / "data"), "train_episodes": 3, "eval_episodes": 3,
           "steps": 6, "data_seed": 0, "workers": 1}  # fmt: skip
    cfg = {"env": env, "model": {"preset": "tiny", "image_size": 20}}
    model = make_compas_world_model(COMPASConfig.tiny(), OneHot(20))
    monkeypatch.setattr(fh, "load_trained", lambda *a, **k: (model, {"config": cfg, "step": 1}))
    return cfg


def test_a_refused_or_failed_fit_leaves_no_trace_and_a_held_folder_is_refused(tmp_path, monkeypatch):
    fh = _recipe("fit_heads")
    _fake_run(fh, monkeypatch, tmp_path)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "checkpoint.pt").write_bytes(b"a training run")
    with pytest.raises(SystemExit, match=r"already holds a run \(checkpoint\.pt\): pick another --out"):
        _main(fh, monkeypatch, tmp_path / "run", "--out", victim)
    assert sorted(p.name for p in victim.iterdir()) == ["checkpoint.pt"]  # not even the lock file
    with pytest.raises(FileNotFoundError):  # no train split: the fit fails before any write
        _main(fh, monkeypatch, tmp_path / "run", "--out", tmp_path / "new")
    assert not (tmp_path / "new").exists()
    held = lock_run_dir(tmp_path / "busy")  # a training (or another fit) running there
    with pytest.raises(SystemExit, match=rf"Another process \(pid {os.getpid()}\) is running in .*busy"):
        _main(fh, monkeypatch, tmp_path / "run", "--out", tmp_path / "busy")
    held.close()


def test_fit_heads_refuses_a_split_that_is_not_the_runs_own(tmp_path, monkeypatch):
    fh = _recipe("fit_heads")
    cfg = _fake_run(fh, monkeypatch, tmp_path)
    split = split_path(cfg["env"]["data_root"], "shapes", "train", image_size=20, episodes=3, steps=6, seed=0)
    collect_dataset("shapes", split, episodes=3, steps=6, seed=7, image_size=20, progress=False)  # another seed
    with pytest.raises(SystemExit, match=r"train split at .* is not the one its name .*seed 7 \(the config wants 0\)"):
        _main(fh, monkeypatch, tmp_path / "run", "--out", tmp_path / "heads")
    assert not (tmp_path / "heads").exists()
