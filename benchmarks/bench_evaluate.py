"""Time of the full evaluation protocol: P eval episodes x horizons 1/5/10, paper Pong model.

    python benchmarks/bench_evaluate.py                 # 1000 Shapes eval episodes at 64x64 (collected once)
    python benchmarks/bench_evaluate.py --episodes 200

The model is untrained (timing does not depend on the weights); the dataset is 2D Shapes at
64x64, the same frame size and token count as Pong (256 tokens), because it collects in seconds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.metrics import evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=50)
    parser.add_argument("--data", type=Path, default=Path("data") / "bench_eval_shapes")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_evaluate.json")
    args = parser.parse_args()
    path = args.data / f"eval-{args.episodes}x100"
    if not (path / "metadata.json").exists():
        collect_dataset("shapes", path, episodes=args.episodes, steps=100, seed=1, workers=2)
    ds = load_dataset(path)
    torch.manual_seed(0)
    wm = make_compas_world_model(COMPASConfig.paper_pong(), OneHot(20))
    t0 = time.perf_counter()
    result = evaluate(wm, ds, horizons=(1, 5, 10), batch_size=args.batch_size)
    seconds = time.perf_counter() - t0
    frames = args.episodes * 10
    print(
        f"evaluate: {args.episodes} episodes x horizons 1/5/10 in {seconds:.1f} s "
        f"({frames / seconds:.1f} predicted frames/s, batch {args.batch_size})"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {
                "episodes": args.episodes,
                "seconds": seconds,
                "batch_size": args.batch_size,
                "model_hits_at_1": {h: v["hits_at_1"] for h, v in result["model"].items()},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
