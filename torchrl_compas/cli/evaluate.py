"""Evaluate trained runs or exported models: ``python recipes/evaluate.py RUN_DIR [RUN_DIR ...]``.

    python recipes/evaluate.py runs/pong-paper-seed0                       # metrics.json, report.md, figures
    python recipes/evaluate.py runs/pong-paper-seed{0,1,2} --out runs/pong  # mean ± std over seeds
    python recipes/evaluate.py runs/pong-paper-seed0 --pool 30 --ties optimistic   # the public code's protocol

A run's own report (metrics.json, report.md, figures) is rewritten only under the protocol it was
computed with; any other protocol writes RUN/eval/<protocol>/ (e.g. eval/pool30-optimistic-...).
A folder of recipes/export.py is evaluated on the eval split its ``train_config.json`` names, and
its report goes to EXPORT/evaluations/<protocol>/ (the export's own files stay as exported).

Each run's checkpoint is read with ``torch.load(weights_only=True)``; its eval split is the one its
config names (collected by the training run). Runs of several models or envs: recipes/compare.py.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.diagnostics import collapse_warnings, diagnose
from torchrl_compas.report import aggregate, markdown_table, write_evaluation
from torchrl_compas.report.evaluation import protocol_folder, same_protocol
from torchrl_compas.training.runs import checkpoint_identity, claim_report_folder, is_export, load_run, model_name


def _same_protocol(metrics: Path, protocol: dict) -> bool:
    """True when there is no report at ``metrics`` yet, or it was computed under ``protocol``."""
    if not metrics.exists():
        return True
    try:
        saved = json.loads(metrics.read_text()).get("protocol", {})
    except json.JSONDecodeError:
        return False
    return same_protocol(saved, protocol)


@torch.no_grad()
def main() -> None:
    parser = argparse.ArgumentParser(description="Evaluate COMPAS (or C-SWM) runs (HITS@1 / MRR at 1/5/10 steps).")
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of recipes/train.py or folders of export.py")
    parser.add_argument("--horizons", nargs="+", type=int, default=[1, 5, 10])
    parser.add_argument("--pool", type=int, default=None, help="episodes in the ranking pool (default: all)")
    parser.add_argument("--ties", choices=("pessimistic", "optimistic"), default="pessimistic")
    parser.add_argument(
        "--distance",
        choices=("hungarian", "flat"),
        default="hungarian",
        help="hungarian (default) or flat: C-SWM's flattened L2, objects in their own order",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--data-root", default=None, help="where the runs' datasets are (default: their config's)")
    parser.add_argument("--collect", action="store_true", help="collect a missing eval split first (the run's own)")
    parser.add_argument(
        "--out", type=Path, default=None, help="report folder of the mean over several runs (required with several)"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier mean report in --out")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)

    if len(args.runs) > 1 and args.out is None:  # the mean would otherwise replace the first run's own report
        raise SystemExit("Several runs: name the folder for their mean with --out (e.g. --out runs/pong-seeds).")
    if args.out is not None:  # before any evaluation: never a run's folder, never an earlier mean unasked
        try:
            claim_report_folder(args.out, ("metrics.json", "report.md"), overwrite=args.overwrite)
        except FileExistsError as err:
            raise SystemExit(str(err)) from None
    results = []
    for run in args.runs:
        try:
            world_model, dataset, cfg = load_run(run, args.device, args.data_root, collect=args.collect)
        except FileNotFoundError as err:
            raise SystemExit(str(err)) from None
        too_long = [h for h in args.horizons if h >= dataset.steps]
        if too_long:
            raise SystemExit(
                f"--horizons {too_long}: the eval episodes of {run} have {dataset.steps} steps, so horizons must be "
                f"below {dataset.steps}."
            )
        result = evaluate(world_model, dataset, horizons=args.horizons, pool_size=args.pool, ties=args.ties,
                          distance=args.distance, seed=args.seed, device=args.device, progress=True)  # fmt: skip
        result["checkpoint"] = checkpoint_identity(run)
        if hasattr(world_model, "tokenizer"):  # COMPAS: collapse diagnostics beside the ranking
            result["diagnostics"] = diagnose(world_model, dataset, seed=args.seed, device=args.device)
            for line in collapse_warnings(result["diagnostics"]):
                print(f"warning: {line}")
        name = model_name(cfg)
        title = f"{name} on {cfg['env']['name']}"
        # the training-time report stays unless this is its protocol: others go to RUN/eval/<protocol>/
        if is_export(run):
            out = run / "evaluations" / protocol_folder(result["protocol"])
        elif _same_protocol(run / "metrics.json", result["protocol"]):
            out = run
        else:
            out = run / "eval" / protocol_folder(result["protocol"])
        paths = write_evaluation(out, result, world_model, dataset, title=title)
        results.append(result)
        print(markdown_table(result, title=f"{title} ({run})", model_name=name))
        print(f"report: {paths['report']}")
    if len(results) > 1:
        agg = aggregate(results)
        out = args.out
        paths = write_evaluation(out, agg, title=f"{name} on {cfg['env']['name']}")
        print(markdown_table(agg, title=f"{name}, {len(results)} runs", model_name=name))
        print(f"report: {paths['report']}")


if __name__ == "__main__":
    main()
