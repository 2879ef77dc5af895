"""Compare trained runs: ``python recipes/compare.py RUN_DIR [RUN_DIR ...]``.

    python recipes/compare.py runs/*                               # every model and env in runs/
    python recipes/compare.py runs/shapes-* --cswm-distance flat   # C-SWM ranked by its own L2
    python recipes/compare.py runs/* --pool 30 --ties optimistic   # the public code's protocol

One paper-style table per env (Pong, TriFinger Push, TriFinger Stack, Shapes): a row per model
(COMPAS, C-SWM, C-SWM soft / hard attention) with mean ± std over its runs (seeds), then the copy
baseline of each model's encoder. Every model is ranked by the same code and protocol
(torchrl_compas.metrics.evaluate): Hungarian-matched distances by default; ``--cswm-distance
flat`` ranks the C-SWM rows by C-SWM's flattened L2 instead (their objects keep their order), and
the caption says so. A run's own metrics.json is reused when it was computed under the same
protocol (``--fresh`` re-evaluates). Writes OUT/compare.md and OUT/compare.json.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import torch

from torchrl_compas.io.files import write_text
from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.evaluate import data_record
from torchrl_compas.report import aggregate, comparison_table, figures
from torchrl_compas.report.evaluation import read_metrics, same_protocol
from torchrl_compas.training.config import MODEL_NAMES, dataset_path, is_cswm
from torchrl_compas.training.runs import checkpoint_identity, claim_report_folder, is_export, load_run, model_name

ENV_ORDER = ("pong", "trifinger_push", "trifinger_stack", "shapes")
ENV_TITLES = {
    "pong": "Atari Pong",
    "trifinger_push": "TriFinger Push",
    "trifinger_stack": "TriFinger Stack",
    "shapes": "2D Shapes",
}


def _cached(run: Path, protocol: dict, checkpoint: dict, data: dict) -> dict | None:
    """The run's metrics.json when it was computed under ``protocol`` from ``checkpoint``, the
    :func:`checkpoint_identity` (step, SHA-256) of the checkpoint now in the run folder, on
    ``data`` (:func:`~torchrl_compas.metrics.evaluate.data_record` of the split now loaded: the same
    split name, episodes and storage checksums); None otherwise."""
    path = run / "metrics.json"
    if not path.exists():
        return None
    result = read_metrics(path)
    same = same_protocol(result.get("protocol", {}), protocol) and result.get("data") == data
    return result if same and result.get("checkpoint") == checkpoint else None


def main() -> None:
    parser = argparse.ArgumentParser(description="One HITS@1 / MRR table per env over COMPAS and C-SWM runs.")
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of recipes/train.py or folders of export.py")
    parser.add_argument("--horizons", nargs="+", type=int, default=[1, 5, 10])
    parser.add_argument("--pool", type=int, default=None, help="episodes in the ranking pool (default: all)")
    parser.add_argument("--ties", choices=("pessimistic", "optimistic"), default="pessimistic")
    parser.add_argument("--cswm-distance", choices=("hungarian", "flat"), default="hungarian",
                        help="distance for the C-SWM rows (COMPAS slots are always Hungarian-matched)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--data-root", default=None, help="where the runs' datasets are (default: their config's)")
    parser.add_argument("--fresh", action="store_true", help="re-evaluate even when a run's metrics.json matches")
    parser.add_argument("--out", type=Path, default=Path("runs/compare"), help="folder for compare.md / compare.json")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier report in --out")
    args = parser.parse_args()
    try:  # before any evaluation: never among a run's files, never over an earlier report unasked
        claim_report_folder(args.out, ("compare.md", "compare.json"), overwrite=args.overwrite)
    except FileExistsError as err:
        raise SystemExit(str(err)) from None

    # (env, eval split) -> model -> results: a table only compares runs on the same eval episodes
    grouped: dict[tuple[str, str], dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for run in args.runs:
        if not (run / "checkpoint.pt").exists() and not is_export(run):
            continue  # e.g. the output folder itself under runs/*
        world_model, dataset, cfg = load_run(run, args.device, args.data_root)
        distance = args.cswm_distance if is_cswm(cfg) else "hungarian"
        horizons = sorted(args.horizons)
        if horizons[-1] >= dataset.steps:
            raise SystemExit(
                f"--horizons {horizons}: the eval episodes of {run} have {dataset.steps} steps; "
                "horizons must be below that."
            )
        pool = args.pool if args.pool is not None else dataset.num_episodes
        protocol = {
            "pool_size": pool,
            "ties": args.ties,
            "seed": args.seed,
            "horizons": horizons,
            "distance_rule": distance,
        }
        identity = checkpoint_identity(run)
        result = None if args.fresh else _cached(run, protocol, identity, data_record(dataset))
        if result is None:
            result = evaluate(world_model, dataset, horizons=horizons, pool_size=pool, ties=args.ties,
                              distance=distance, seed=args.seed, device=args.device, progress=True)  # fmt: skip
            result["checkpoint"] = identity
        split = dataset_path(cfg, "eval")
        grouped[(cfg["env"]["name"], f"{split.parent.name}/{split.name}")][model_name(cfg)].append(result)
        print(
            f"{run}: {model_name(cfg)} on {cfg['env']['name']}, "
            f"1-step HITS@1 {result['model'][horizons[0]]['hits_at_1']:.2f}"
        )
    if not grouped:
        raise SystemExit("No run folders (with checkpoint.pt) or exported models among the arguments.")

    order = {name: i for i, name in enumerate(MODEL_NAMES.values())}
    tables, summary = [], {}
    rank = {e: i for i, e in enumerate(ENV_ORDER)}
    for env, split in sorted(grouped, key=lambda key: (rank.get(key[0], len(rank)), key[1])):
        models = dict(sorted(grouped[env, split].items(), key=lambda kv: order.get(kv[0], len(order))))
        merged = {name: aggregate(results) for name, results in models.items()}
        runs = ", ".join(f"{name} {len(results)}" for name, results in models.items())
        title = f"{ENV_TITLES.get(env, env)}, eval split {split} (runs: {runs})"
        tables.append(comparison_table(merged, title=title))
        summary[f"{env}/{split}"] = merged
        if figures.available():  # the figure needs matplotlib (the recipes extra)
            name = f"horizons-{env}-{split.replace('/', '-')}.png"
            figures.save_figure(figures.horizon_figure(merged, title=ENV_TITLES.get(env, env)), args.out / name)
            tables.append(f"![HITS@1 and MRR against the horizon]({name})\n")
    text = "\n".join(tables)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    write_text(args.out / "compare.md", "# COMPAS and C-SWM baselines\n\n" + text)
    write_text(args.out / "compare.json", json.dumps(summary, indent=2, default=list))
    print(f"report: {args.out / 'compare.md'}")


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
