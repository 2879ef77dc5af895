"""One table row per run from their metrics.json: the main job at every seed.

    python experiments/seeds/seed_table.py RUN [RUN ...] [--json OUT]

Prints a Markdown table: HITS@1 at 1/5/10 steps (model and copy, the margin), binding (FG-ARI,
mBO, own-slot share and per object) and the dVAE's foreground token count, with each run's seed.
Outputs: the README's seed tables, and ``--json``: ``results/shapes-*-seeds.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run folders (metrics.json, config.yaml)")
    p.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = p.parse_args(argv)
    rows = []
    columns = ["seed", "HITS@1 1 / 5 / 10", "copy 1 / 5 / 10", "margin 5 / 10", "FG-ARI", "mBO", "own slots"]
    print("| " + " | ".join([*columns, "per object", "fg tokens"]) + " |")
    print("|---|---|---|---|---|---|---|---|---|")
    for run in args.runs:
        m = json.loads((run / "metrics.json").read_text())
        seed = yaml.safe_load((run / "config.yaml").read_text())["seed"]
        hits = [m["model"][h]["hits_at_1"] for h in ("1", "5", "10")]
        copy = [m["copy"][h]["hits_at_1"] for h in ("1", "5", "10")]
        b, d = m.get("binding", {}), m.get("diagnostics", {})
        row = {"run": str(run), "seed": seed, "hits_at_1": hits, "copy_hits_at_1": copy, "binding": b,
               "fg_tokens_distinct": d.get("fg_tokens_distinct"), "protocol": m["protocol"]["pool_size"]}  # fmt: skip
        rows.append(row)
        per = ", ".join(f"{k.split()[-1]} {v:.2f}" for k, v in b.get("own_slot_by_object", {}).items())
        print(f"| {seed} | {' / '.join(f'{x:.2f}' for x in hits)} | {' / '.join(f'{x:.2f}' for x in copy)} | "
              f"{hits[1] - copy[1]:+.2f} / {hits[2] - copy[2]:+.2f} | {b.get('fg_ari', float('nan')):.2f} | "
              f"{b.get('mbo', float('nan')):.2f} | {b.get('own_slot_share', float('nan')):.2f} | {per} | "
              f"{row['fg_tokens_distinct']} |")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
