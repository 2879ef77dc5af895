"""The paper's Tables 1-3, reproduced side by side: COMPAS against C-SWM and both action-attention
variants on TriFinger Push, TriFinger Stack or Atari Pong, one command per table.

    python recipes/paper_tables.py --env pong                    # CPU scale: collect, train, evaluate, table
    python recipes/paper_tables.py --env push --models compas cswm --seeds 0
    python recipes/paper_tables.py --env pong --tables-only      # the tables again, from results/ alone
    python recipes/paper_tables.py --env stack --scale paper     # the paper's settings (a GPU; see README)
    python recipes/paper_tables.py --env push --models compas --set optim.changed_tokens_weight=5 --variant w5
    python recipes/paper_tables.py --env stack --set env.arms=false optim.rare_tokens_power=0 --variant plain

For every model and seed it trains a run with ``recipes/train.py`` under RUNS/ENV/MODEL-seedS
(``--runs``, default ``runs/paper-tables``): a finished run is skipped, an interrupted one resumed
from its checkpoint. Each run is then evaluated under both protocols, HITS@1 and MRR at 1, 5 and 10
steps: the honest one (every eval episode in the pool, pessimistic ties) and the paper's (a pool of
30, optimistic ties), each with the copy baseline of the model's own encoder. What lands in
OUT/ENV/ (``--out``, default ``results/paper-tables``): each run's ``metrics-honest.json`` and
``metrics-paper.json`` (with its checkpoint's step and hash, and its training minutes) and
``table.md``: mean ± std over seeds beside the paper's numbers. An evaluation is reused while its
run's checkpoint is unchanged. ``--set KEY=VALUE ... --variant NAME`` trains the same runs with
extra ``recipes/train.py`` overrides as MODEL-NAME-seedS, tabled apart in ``table-NAME.md``.

TriFinger is drawn as the paper shows it, each fingertip hanging from its arm (``env.arms=true``);
the ``plain`` variant above is the bare fingertips these tables were first run on.

Scales (``--scale``): ``cpu`` fits this project's 2-core CPU (at most about 45 training minutes per
run at one thread: 64 px frames, a few hundred train episodes, step counts set from measured speeds;
see ``SCALES``); ``paper`` is the paper's protocol (``experiment=paper``: 1200 / 1000 episodes of
100 steps, 96 px TriFinger, Table 7's optimisation); ``tiny`` is a smoke test of the recipe itself.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch

from torchrl_compas.io.checkpoint import LATEST, load_checkpoint
from torchrl_compas.io.files import atomic_output, write_text
from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.evaluate import data_record
from torchrl_compas.training.runs import checkpoint_identity, load_run

ROOT = Path(__file__).resolve().parents[1]
ENVS = {"push": "trifinger_push", "stack": "trifinger_stack", "pong": "pong"}
TITLES = {"push": "TriFinger Push (Table 1)", "stack": "TriFinger Stack (Table 2)", "pong": "Atari Pong (Table 3)"}
MODELS = ("cswm", "cswm_hard", "cswm_soft", "compas")
NAMES = {"cswm": "C-SWM", "cswm_hard": "C-SWM hard attention", "cswm_soft": "C-SWM soft attention", "compas": "COMPAS"}
HORIZONS = (1, 5, 10)
FIGURES = ("config.yaml", "slots.png", "rollout_labelled.png", "slot_masks.png", "rollout.png")
"""What a run's results folder keeps of its run folder besides the numbers (small files)."""
PROTOCOLS = {
    "honest": {"pool_size": None, "ties": "pessimistic"},
    "paper": {"pool_size": 30, "ties": "optimistic"},
}

# The paper's Tables 1-3: (MRR, HITS@1) at 1, 5 and 10 steps, each (mean, std) over 3 seeds.
PAPER: dict[str, dict[str, list[tuple[tuple[float, float], tuple[float, float]]]]] = {
    "push": {
        "cswm": [((0.33, 0.05), (0.18, 0.05)), ((0.27, 0.06), (0.15, 0.04)), ((0.14, 0.05), (0.06, 0.02))],
        "cswm_hard": [((0.11, 0.03), (0.04, 0.01)), ((0.07, 0.03), (0.03, 0.02)), ((0.04, 0.01), (0.01, 0.00))],
        "cswm_soft": [((0.35, 0.08), (0.20, 0.06)), ((0.26, 0.06), (0.15, 0.03)), ((0.11, 0.02), (0.06, 0.01))],
        "compas": [((0.85, 0.10), (0.77, 0.13)), ((0.29, 0.09), (0.16, 0.10)), ((0.24, 0.04), (0.11, 0.02))],
    },
    "stack": {
        "cswm": [((0.08, 0.02), (0.03, 0.01)), ((0.08, 0.02), (0.02, 0.01)), ((0.07, 0.01), (0.03, 0.01))],
        "cswm_hard": [((0.02, 0.01), (0.01, 0.00)), ((0.03, 0.00), (0.01, 0.00)), ((0.04, 0.00), (0.01, 0.00))],
        "cswm_soft": [((0.12, 0.02), (0.04, 0.01)), ((0.12, 0.04), (0.04, 0.02)), ((0.08, 0.03), (0.03, 0.01))],
        "compas": [((0.99, 0.01), (0.98, 0.02)), ((0.49, 0.11), (0.37, 0.14)), ((0.34, 0.07), (0.17, 0.05))],
    },
    "pong": {
        "cswm": [((0.17, 0.01), (0.18, 0.02)), ((0.01, 0.01), (0.01, 0.02)), ((0.03, 0.03), (0.03, 0.03))],
        "cswm_hard": [((0.18, 0.02), (0.16, 0.01)), ((0.04, 0.06), (0.03, 0.04)), ((0.02, 0.02), (0.01, 0.01))],
        "cswm_soft": [((0.17, 0.00), (0.16, 0.02)), ((0.04, 0.04), (0.03, 0.03)), ((0.05, 0.05), (0.05, 0.05))],
        "compas": [((0.42, 0.14), (0.32, 0.08)), ((0.23, 0.03), (0.14, 0.01)), ((0.19, 0.05), (0.03, 0.07))],
    },
}

# COMPAS's best settings of the slot-binding work (README "Where we differ", binding on Pong and
# TriFinger Push): the dVAE's unused codes split in its warm start, then frozen; fixed keys and
# farthest-point starting slots; Pong random key codes, TriFinger hue keys and the token terms
# weighted towards rare codes (a cube is 2% of a frame's tokens: the plain mean spends the decoder
# on the arena).
_COMPAS_COMMON = [
    "model=small", "model.image_size=64", "model.num_slots=8", "model.slot_init=farthest", "model.fixed_keys=true",
    "model.key_position=0", "model.local_decoder=true", "model.dynamics=tokens", "optim.batch_size=32",
    "optim.split_codes_every=10", "optim.freeze_dvae=true", "optim.tau_steps=800", "optim.dvae_warmup_steps=800",
    "optim.warmup_steps=200", "optim.lr_schedule=cosine",
]  # fmt: skip
_COMPAS_ENV = {
    "pong": ["optim.codebook_coef=0", "optim.foreground_weight=20"],
    "push": ["model.appearance_keys=true", "model.appearance_hue=true", "optim.rare_tokens_power=0.5"],
    "stack": ["model.appearance_keys=true", "model.appearance_hue=true", "optim.rare_tokens_power=0.5"],
}
# TriFinger as the paper shows it: each fingertip hangs from its arm (CausalWorld renders the robot's
# arms; a bare fingertip is one 4x4-pixel token at 64 px, too small to bind or to draw).
_ARMS = ["env.arms=true"]
_CSWM_CPU = ["model.image_size=64", "optim.batch_size=256", "optim.lr_schedule=constant", "optim.dvae_warmup_steps=0"]

SCALES: dict[str, dict[str, Any]] = {
    # Steps from measured speeds at one thread on the 2-vCPU AMD EPYC: COMPAS 64 px batch 32, about
    # 0.33 s a dVAE warm-start step and 2.1 s a whole-model step (1700 steps: ~40 min); C-SWM at
    # batch 256, estimated from benchmarks/bench_baselines.py (hard attention costs ~3x on TriFinger).
    "cpu": {
        "data": {
            "pong": ["env.train_episodes=300", "env.eval_episodes=200", "env.workers=1"],
            # TriFinger renders ~60 frames/s a process: two collector processes halve its 120k frames' ~35 min
            "push": ["env.train_episodes=1000", "env.eval_episodes=200", "env.workers=2", *_ARMS],
            "stack": ["env.train_episodes=1000", "env.eval_episodes=200", "env.workers=2", *_ARMS],
        },
        "models": {
            "compas": lambda env: [*_COMPAS_COMMON, *_COMPAS_ENV[env], "optim.max_steps=1700"],
            "cswm": lambda env: [*_CSWM_CPU, f"optim.max_steps={1200 if env == 'pong' else 800}"],
            "cswm_soft": lambda env: [*_CSWM_CPU, f"optim.max_steps={1200 if env == 'pong' else 800}"],
            "cswm_hard": lambda env: [*_CSWM_CPU, f"optim.max_steps={1100 if env == 'pong' else 270}"],
        },
        "common": ["validation.every=0", "checkpoint.every=250", "threads=1"],
    },
    "paper": {
        "data": {env: [] if env == "pong" else _ARMS for env in ENVS},
        "models": {
            "compas": lambda env: ["model=paper"],
            "cswm": lambda env: [],
            "cswm_soft": lambda env: [],
            "cswm_hard": lambda env: [],
        },
        "common": ["experiment=paper"],
    },
    "tiny": {  # a smoke test of this recipe: minutes in all, numbers meaningless
        "data": {env: ["env.train_episodes=4", "env.eval_episodes=30", "env.steps=12"] for env in ENVS},
        "models": {
            "compas": lambda env: [
                "model=tiny",
                "optim.max_steps=3",
                "optim.dvae_warmup_steps=1",
                "optim.batch_size=4",
            ],  # fmt: skip
            "cswm": lambda env: ["model.image_size=32", "optim.max_steps=2", "optim.batch_size=4"],
            "cswm_soft": lambda env: ["model.image_size=32", "optim.max_steps=2", "optim.batch_size=4"],
            "cswm_hard": lambda env: ["model.image_size=32", "optim.max_steps=2", "optim.batch_size=4"],
        },
        "common": ["validation.every=0", "threads=1", "env.workers=1", "progress=false", "device=cpu"],
    },
}


def train_overrides(scale: str, env: str, model: str, seed: int) -> list[str]:
    """The ``recipes/train.py`` overrides of one run of a table (without its ``run_dir``). Its final
    evaluation is the honest protocol's (``metrics.json``, ``report.md`` and the slot figures)."""
    s = SCALES[scale]
    preset = [] if model == "compas" else [f"model={model}"]
    return [f"env={ENVS[env]}", *preset, *s["data"][env], *s["models"][model](env), *s["common"],
            "validation.final_eval=true", "validation.horizons=[1,5,10]", "validation.pool_size=null",
            "validation.ties=pessimistic", f"seed={seed}"]  # fmt: skip


def _run_status(run: Path) -> str:
    """``"done"`` (training ended at its checkpoint's step: ``train.log`` says so), ``"partial"`` (a
    checkpoint to resume from), ``"claimed"`` (a folder without a checkpoint: started afresh) or
    ``"new"``."""
    if (run / LATEST).is_file():
        step = int(load_checkpoint(run / LATEST)["step"])
        log = run / "train.log"
        done = log.is_file() and f"done: {step} steps;" in log.read_text()
        return "done" if done else "partial"
    return "claimed" if run.exists() else "new"


def train(run: Path, overrides: list[str], log) -> float:
    """Train (or resume) one run in a subprocess; returns its wall time in seconds."""
    status = _run_status(run)
    if status == "done":
        log(f"{run}: trained, skipped")
        return 0.0
    flag = {"partial": ["resume=true"], "claimed": ["overwrite=true"], "new": []}[status]
    cmd = [sys.executable, str(ROOT / "recipes" / "train.py"), *overrides, f"run_dir={run}", *flag]
    log(f"{run}: {'resuming' if status == 'partial' else 'training'}: {' '.join(cmd[1:])}")
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT)
    return time.perf_counter() - t0


def evaluate_run(run: Path, out: Path, *, seed: int = 0, log=print) -> dict[str, dict[str, Any]]:
    """Both protocols' results of one run, written to ``out/metrics-PROTOCOL.json``: reused while
    the run's checkpoint, the eval seed and the eval split (its name, episodes and checksums, the
    split verified byte for byte on loading) are unchanged. It runs at the run's training threads
    (``threads``; null: torch's default): beside a second training, every core would slow both."""
    identity = checkpoint_identity(run)
    saved_run = load_checkpoint(run / LATEST)
    world_model, dataset, cfg = load_run(run)
    if cfg.get("threads") is not None:
        torch.set_num_threads(int(cfg["threads"]))
    data = data_record(dataset)
    results = {}
    for name, protocol in PROTOCOLS.items():
        path = out / f"metrics-{name}.json"
        candidates = [path, run / "metrics.json"] if name == "honest" else [path]  # training's own report
        for candidate in candidates:
            if candidate.is_file():
                saved = json.loads(candidate.read_text())
                same = saved.get("checkpoint") == identity and saved.get("data") == data
                if same and _matches(saved, protocol, dataset.num_episodes, seed):
                    results[name] = saved
                    break
        if name not in results:
            with torch.no_grad():
                results[name] = evaluate(world_model, dataset, horizons=list(HORIZONS), seed=seed, **protocol)
            results[name]["checkpoint"] = identity
            log(f"{run}: evaluated ({name})")
        result = results[name]
        # the training loop's time, validations excluded
        result.update(train_minutes=saved_run.get("train_seconds", 0.0) / 60, run=str(run),
                      command=saved_run.get("command"))  # fmt: skip
        out.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(result, indent=2, default=float) + "\n")
    for name in FIGURES:  # the pictures of the run's own report, beside its numbers
        if (run / name).is_file():
            with atomic_output(out / name) as tmp:
                shutil.copy2(run / name, tmp)
    return results


def _matches(saved: dict[str, Any], protocol: dict[str, Any], episodes: int, seed: int) -> bool:
    """Whether a saved result was computed under ``protocol`` (a pool of None: all ``episodes``)
    with eval seed ``seed``, at every horizon of the tables."""
    p = saved.get("protocol", {})
    pool = episodes if protocol["pool_size"] is None else protocol["pool_size"]
    same = p.get("pool_size") == pool and p.get("ties") == protocol["ties"] and p.get("seed") == seed
    return same and sorted(int(h) for h in saved.get("model", {})) == list(HORIZONS)


def _mean_std(values: list[float]) -> str:
    if not values:
        return "-"
    mean = statistics.fmean(values)
    return f"{mean:.2f} ± {statistics.stdev(values):.2f}" if len(values) > 1 else f"{mean:.2f}"


def table(env: str, out: Path, models: tuple[str, ...] = MODELS, variant: str | None = None) -> str:
    """``table.md`` of one env from the ``metrics-*.json`` under ``out`` alone; with ``variant``,
    ``table-VARIANT.md`` from the runs ``MODEL-VARIANT-seedS`` (trained with ``--set``)."""
    runs_of = f"-{variant}-seed" if variant else "-seed"
    lines = [f"# {TITLES[env]}{f', variant {variant}' if variant else ''}: ours beside the paper's", ""]
    for name, protocol in PROTOCOLS.items():
        pool = "every eval episode" if protocol["pool_size"] is None else f"a pool of {protocol['pool_size']}"
        lines += [f"## {name} protocol: {pool}, {protocol['ties']} ties", ""]
        head = " | ".join(f"{h} step MRR | {h} step HITS@1" for h in HORIZONS)
        lines += [f"| model | seeds | {head} | FG-ARI | train min |", "|---" * (4 + 2 * len(HORIZONS)) + "|"]
        for model in models:
            runs = [json.loads(p.read_text()) for p in sorted(out.glob(f"{model}{runs_of}*/metrics-{name}.json"))]
            for who in ("model", "copy"):
                if not runs:
                    continue
                cells = []
                for h in HORIZONS:
                    for metric in ("mrr", "hits_at_1"):
                        cells.append(_mean_std([float(r[who][str(h)][metric]) for r in runs]))
                fg = [float(r["binding"]["fg_ari"]) for r in runs if "binding" in r] if who == "model" else []
                minutes = [float(r["train_minutes"]) for r in runs if r.get("train_minutes")] if who == "model" else []
                name_ = NAMES[model] + (f" ({variant})" if variant else "")
                label = name_ if who == "model" else f"copy ({name_}'s encoder)"
                row = [label, str(len(runs)), *cells, _mean_std(fg), _mean_std(minutes)]
                lines.append("| " + " | ".join(row) + " |")
            if name == "paper":
                cells = [f"{m:.2f} ± {s:.2f}" for pair in PAPER[env][model] for (m, s) in pair]
                lines.append(f"| {NAMES[model]}, the paper | 3 | {' | '.join(cells)} | - | - |")
        lines.append("")
    lines.append(
        "Ours: mean ± std over the seeds run (the `seeds` column), Hungarian-matched slot distances, eval seed 0. "
        "The paper's numbers come from its own protocol (a pool of 30, optimistic ties), so only the paper "
        "protocol's rows compare with them. Commands: each run's `metrics-*.json` (`command`)."
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", choices=tuple(ENVS), required=True, help="the table: push, stack or pong")
    parser.add_argument("--scale", choices=tuple(SCALES), default="cpu", help="cpu (default), paper or tiny")
    parser.add_argument("--models", nargs="+", choices=MODELS, default=list(MODELS), help="default: all four")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="default: 0 1 2")
    parser.add_argument("--runs", type=Path, default=Path("runs/paper-tables"), help="where the runs are trained")
    parser.add_argument("--out", type=Path, default=Path("results/paper-tables"), help="where results and tables go")
    parser.add_argument("--data-root", type=Path, default=Path("data"), help="where the datasets are collected")
    parser.add_argument("--tables-only", action="store_true", help="write table.md from OUT alone, train nothing")
    parser.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                        help="train.py overrides on top of the scale's, for a --variant")  # fmt: skip
    parser.add_argument("--variant", help="a variant's name: runs MODEL-VARIANT-seedS, table table-VARIANT.md")
    args = parser.parse_args(argv)
    if bool(args.set) != bool(args.variant) and not (args.variant and args.tables_only):
        parser.error("--set and --variant go together: --set KEY=VALUE ... --variant NAME (NAME names the runs).")
    if args.variant is not None and (not args.variant.replace("_", "").isalnum() or "seed" in args.variant):
        parser.error(f"--variant {args.variant!r}: use letters, digits and '_' only (and not 'seed'), e.g. w5.")
    bad = [o for o in args.set if "=" not in o]
    if bad:
        parser.error(f"--set {' '.join(bad)}: each override is KEY=VALUE, e.g. optim.changed_tokens_weight=5.")
    out = args.out / args.env
    tag = f"-{args.variant}" if args.variant else ""
    if not args.tables_only:
        for model in args.models:
            for seed in args.seeds:
                run = args.runs / args.env / f"{model}{tag}-seed{seed}"
                overrides = [*train_overrides(args.scale, args.env, model, seed), f"env.data_root={args.data_root}",
                             *args.set]  # fmt: skip
                train(run, overrides, print)
                evaluate_run(run, out / run.name)
    elif not out.is_dir():
        raise SystemExit(f"--tables-only: no results at {out}; run without --tables-only first.")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"table{tag}.md"
    write_text(path, table(args.env, out, variant=args.variant))
    print(path.read_text())
    print(f"table: {path}")


if __name__ == "__main__":
    main()
