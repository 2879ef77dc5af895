"""recipes/paper_tables.py: the tables from saved results (known answers), and the whole recipe at
its tiny scale (train, evaluate both protocols, skip what is done, tables from results alone)."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import types
from pathlib import Path

import pytest
import torch

from tests import preloaded

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "recipes" / "paper_tables.py"


@pytest.fixture(scope="module")
def pt():
    """``recipes/paper_tables.py`` imported as a module."""
    spec = importlib.util.spec_from_file_location("paper_tables_recipe", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _result(hits: float, copy: float, pool: int, ties: str, fg_ari: float | None = None, seed: int = 0,
            horizons: tuple[int, ...] = (1, 5, 10)) -> dict:  # fmt: skip
    model = {str(h): {"mrr": hits + 0.1, "hits_at_1": hits} for h in horizons}
    copies = {str(h): {"mrr": copy + 0.1, "hits_at_1": copy} for h in horizons}
    protocol = {"pool_size": pool, "ties": ties, "seed": seed}
    out = {"protocol": protocol, "model": model, "copy": copies, "train_minutes": 40.0}
    if fg_ari is not None:
        out["binding"] = {"fg_ari": fg_ari}
    return out


def test_the_table_gives_mean_and_std_over_seeds_beside_the_papers_numbers(pt, tmp_path):
    for seed, (hits, fg) in enumerate([(0.5, 0.4), (0.7, 0.6)]):
        run = tmp_path / f"compas-seed{seed}"
        run.mkdir()
        (run / "metrics-honest.json").write_text(json.dumps(_result(hits, 0.1, 200, "pessimistic", fg)))
        (run / "metrics-paper.json").write_text(json.dumps(_result(hits + 0.2, 0.3, 30, "optimistic", fg)))
    text = pt.table("pong", tmp_path, ("compas",))
    honest, paper = text.split("## paper protocol")
    # mean ± std (sample std) of 0.5 and 0.7, at every horizon; FG-ARI 0.5 ± 0.14; 2 seeds
    assert "| COMPAS | 2 | 0.70 ± 0.14 | 0.60 ± 0.14 | 0.70 ± 0.14 | 0.60 ± 0.14 |" in honest
    assert "| 0.50 ± 0.14 | 40.00 ± 0.00 |" in honest
    assert "| copy (COMPAS's encoder) | 2 | 0.20 ± 0.00 | 0.10 ± 0.00 |" in honest
    assert ", the paper |" not in honest  # the paper's numbers sit beside its own protocol only
    assert "| COMPAS | 2 | 0.90 ± 0.14 | 0.80 ± 0.14 |" in paper
    assert "| COMPAS, the paper | 3 | 0.42 ± 0.14 | 0.32 ± 0.08 | 0.23 ± 0.03 | 0.14 ± 0.01 |" in paper
    assert all(line.count("|") == 11 for line in text.splitlines() if line.startswith("|"))  # 10 columns


def test_a_saved_result_is_reused_only_under_its_own_protocol_and_eval_seed(pt):
    honest, paper = pt.PROTOCOLS["honest"], pt.PROTOCOLS["paper"]
    assert pt._matches(_result(0.5, 0.1, 200, "pessimistic"), honest, episodes=200, seed=0)
    assert not pt._matches(_result(0.5, 0.1, 30, "pessimistic"), honest, episodes=200, seed=0)  # a smaller pool
    assert not pt._matches(_result(0.5, 0.1, 200, "optimistic"), honest, episodes=200, seed=0)
    assert pt._matches(_result(0.5, 0.1, 30, "optimistic"), paper, episodes=200, seed=0)
    # training's own report ranks from the run's seed: other start steps, not the table's eval seed 0
    assert not pt._matches(_result(0.5, 0.1, 200, "pessimistic", seed=1), honest, episodes=200, seed=0)
    assert not pt._matches(_result(0.5, 0.1, 200, "pessimistic", horizons=(1, 5)), honest, episodes=200, seed=0)


def test_every_run_of_a_table_shares_its_data_and_evaluates_the_paper_horizons(pt):
    for env in pt.ENVS:
        runs = {model: pt.train_overrides("cpu", env, model, 1) for model in pt.MODELS}
        data = [o for o in runs["compas"] if o.startswith("env.")]
        assert all(set(data) <= set(o) for o in runs.values())  # the same data for every model
        for overrides in runs.values():
            assert "validation.horizons=[1,5,10]" in overrides and "seed=1" in overrides
            assert "threads=1" in overrides
    assert "optim.foreground_weight=20" in pt.train_overrides("cpu", "pong", "compas", 0)  # its best binding
    assert "model.appearance_hue=true" in pt.train_overrides("cpu", "push", "compas", 0)
    for scale in ("cpu", "paper"):  # TriFinger with its arms drawn, for every model; Pong has none
        for env in ("push", "stack"):
            assert all("env.arms=true" in pt.train_overrides(scale, env, m, 0) for m in pt.MODELS)
        assert not any("env.arms=true" in pt.train_overrides(scale, "pong", m, 0) for m in pt.MODELS)
    assert "optim.rare_tokens_power=0.5" in pt.train_overrides("cpu", "stack", "compas", 0)
    assert not any("rare_tokens_power" in o for o in pt.train_overrides("cpu", "stack", "cswm", 0))


@pytest.mark.parametrize("threads", [1, None])
def test_the_evaluation_keeps_the_trainings_threads(pt, tmp_path, monkeypatch, threads):
    """Each protocol is evaluated at the run's own ``threads`` (null: the threads as they were)."""
    before = torch.get_num_threads()
    seen = []
    dataset = types.SimpleNamespace(num_episodes=200)
    monkeypatch.setattr(pt, "checkpoint_identity", lambda run: {"step": 1})
    monkeypatch.setattr(pt, "load_checkpoint", lambda path: {"train_seconds": 60.0})
    monkeypatch.setattr(pt, "load_run", lambda run: (None, dataset, {"threads": threads}))
    monkeypatch.setattr(pt, "data_record", lambda ds: {})
    monkeypatch.setattr(pt, "evaluate", lambda *a, **k: seen.append(torch.get_num_threads()) or {})
    torch.set_num_threads(2)
    try:
        pt.evaluate_run(tmp_path / "run", tmp_path / "out", log=lambda m: None)
    finally:
        torch.set_num_threads(before)
    assert seen == [1 if threads == 1 else 2] * len(pt.PROTOCOLS)


def test_a_variant_has_its_own_runs_and_table(pt, tmp_path):
    for run, hits in (("compas-seed0", 0.5), ("compas-w5-seed0", 0.7), ("compas-w5-seed1", 0.9)):
        (tmp_path / run).mkdir()
        for name, pool, ties in (("honest", 200, "pessimistic"), ("paper", 30, "optimistic")):
            (tmp_path / run / f"metrics-{name}.json").write_text(json.dumps(_result(hits, 0.1, pool, ties)))
    plain, w5 = pt.table("push", tmp_path, ("compas",)), pt.table("push", tmp_path, ("compas",), variant="w5")
    assert "| COMPAS | 1 | 0.60 | 0.50 |" in plain and "(w5)" not in plain  # the variant stays out of table.md
    assert "| COMPAS (w5) | 2 | 0.90 ± 0.14 | 0.80 ± 0.14 |" in w5 and "| copy (COMPAS (w5)'s encoder) | 2 |" in w5
    assert w5.startswith("# TriFinger Push (Table 1), variant w5:")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--set", "optim.lr=1"], "--set and --variant go together"),
        (["--variant", "w5"], "--set and --variant go together"),
        (["--set", "optim.lr", "--variant", "w5"], "each override is KEY=VALUE"),
        (["--set", "optim.lr=1", "--variant", "w-5"], "letters, digits and '_' only"),
    ],
)
def test_set_and_variant_are_checked_before_any_work(pt, tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit):
        pt.main(["--env", "push", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), *argv])
    assert message in capsys.readouterr().err and not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_the_recipe_trains_evaluates_skips_and_rewrites_its_tables(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    args = [sys.executable, str(RECIPE), "--env", "pong", "--scale", "tiny", "--seeds", "0", "--models", "compas",
            "cswm", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "out"),
            "--data-root", str(tmp_path / "data")]  # fmt: skip
    first = preloaded.run(args, capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    out = tmp_path / "out" / "pong"
    for model in ("compas", "cswm"):
        honest = json.loads((out / f"{model}-seed0" / "metrics-honest.json").read_text())
        paper = json.loads((out / f"{model}-seed0" / "metrics-paper.json").read_text())
        assert honest["protocol"]["pool_size"] == 30 and honest["protocol"]["ties"] == "pessimistic"
        assert paper["protocol"]["pool_size"] == 30 and paper["protocol"]["ties"] == "optimistic"
        assert sorted(honest["model"]) == ["1", "10", "5"] and honest["checkpoint"]["step"] > 0
    table = (out / "table.md").read_text()
    again = preloaded.run(args, capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("trained, skipped") == 2 and "evaluated" not in again.stdout
    assert (out / "table.md").read_text() == table
    saved = json.loads((out / "cswm-seed0" / "metrics-paper.json").read_text())  # as if other data: evaluated again
    saved["data"]["checksums"] = {"pixels.memmap": "0" * 64}
    (out / "cswm-seed0" / "metrics-paper.json").write_text(json.dumps(saved))
    third = preloaded.run(args, capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert third.returncode == 0, third.stderr[-3000:]
    assert third.stdout.count("evaluated") == 1 and "cswm-seed0: evaluated (paper)" in third.stdout
    assert (out / "table.md").read_text() == table
    (out / "table.md").unlink()
    only = preloaded.run([*args[:4], "--tables-only", "--models", "compas", "cswm", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)  # fmt: skip
    assert only.returncode == 0, only.stderr[-3000:]
    assert (out / "table.md").read_text() == table
