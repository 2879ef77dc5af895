"""The binding of a run's current checkpoint (even mid-training), on its eval split:

    python experiments/binding/binding_probe.py RUN [RUN ...] [--pool 200] [--horizons 1]

Prints one JSON line per run: the step, FG-ARI, mBO, the own-slot share and per-object shares,
HITS@1 of the model and of copying, and the dVAE's foreground token count (``diagnose``),
without writing into the run folder. Outputs: stdout only; no file under ``results/``.
"""

from __future__ import annotations

import argparse
import json

import torch

from torchrl_compas.io.checkpoint import load_checkpoint
from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.diagnostics import diagnose
from torchrl_compas.training.runs import load_run


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", type=str, nargs="+", help="run folders (with checkpoint.pt)")
    p.add_argument("--pool", type=int, default=200, help="the ranking's candidate pool")
    p.add_argument("--horizons", type=int, nargs="+", default=[1], help="the steps HITS@1 is measured at")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    for run in args.runs:
        wm, ds, _ = load_run(run)
        step = int(load_checkpoint(f"{run}/checkpoint.pt")["step"])
        r = evaluate(wm, ds, horizons=args.horizons, pool_size=args.pool, seed=0)
        d = diagnose(wm, ds, generate=False)
        ranks = {h: (round(r["model"][h]["hits_at_1"], 3), round(r["copy"][h]["hits_at_1"], 3)) for h in args.horizons}
        row = {"run": run, "step": step, "binding": r.get("binding"), "hits_at_1_model_copy": ranks}
        row.update(fg_tokens_distinct=d["fg_tokens_distinct"], mask_entropy=d["mask_entropy"])
        print(json.dumps(row))


if __name__ == "__main__":
    main()
