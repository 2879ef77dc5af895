"""Speed of the [P, P] Hungarian-matched slot distance matrix (target: P = 1000, K = 5 in < 30 s).

python benchmarks/bench_metrics.py --pool 1000 --slots 5 --dim 64
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from torchrl_compas.metrics import hits_at_k, mean_reciprocal_rank, slot_distance_matrix


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pool", type=int, default=1000)
    parser.add_argument("--slots", type=int, default=5)
    parser.add_argument("--dim", type=int, default=64)
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_metrics.json")
    args = parser.parse_args()
    g = torch.Generator().manual_seed(0)
    targets = torch.randn(args.pool, args.slots, args.dim, generator=g)
    preds = targets + 0.5 * torch.randn(args.pool, args.slots, args.dim, generator=g)
    times = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        d = slot_distance_matrix(targets, preds)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(
        f"[{args.pool}, {args.pool}] distance matrix, K = {args.slots}, D = {args.dim}: {med:.2f} s "
        f"(median of {args.reps}); HITS@1 {hits_at_k(d):.3f}, MRR {mean_reciprocal_rank(d):.3f}"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"pool": args.pool, "slots": args.slots, "dim": args.dim, "median_s": med, "times_s": times}, indent=2
        )
    )


if __name__ == "__main__":
    main()
