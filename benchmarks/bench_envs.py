"""Environment and collection speed: frames/s per env with 1 and 2 workers, disk bytes per 1000 frames.

    python benchmarks/bench_envs.py                       # all envs, 1 and 2 workers
    python benchmarks/bench_envs.py --envs trifinger_push --frames 2000

Frames/s is measured end to end through ``collect_dataset`` (TorchRL collector + memmap writes);
the TriFinger figure also gets a raw render-loop number (one worker, labels on and off), the
target being at least 200 frames/s per worker at 96x96. Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from torchrl_compas.data import collect_dataset
from torchrl_compas.envs import ENV_NAMES
from torchrl_compas.envs.trifinger import TriFingerEnv


def folder_bytes(path: Path) -> int:
    return sum(f.stat().st_blocks * 512 for f in path.rglob("*") if f.is_file())


def bench_collect(env: str, frames: int, workers: int, steps: int = 100) -> dict:
    episodes = max(workers, frames // steps)
    tmp = Path(tempfile.mkdtemp(prefix=f"bench_{env}_"))
    try:
        t0 = time.perf_counter()
        path = collect_dataset(env, tmp / "ds", episodes=episodes, steps=steps, seed=0, workers=workers, progress=False)
        seconds = time.perf_counter() - t0
        meta = json.loads((path / "metadata.json").read_text())
        n = episodes * steps
        return {
            "workers": workers,
            "frames": n,
            "seconds_total": seconds,
            "seconds_collecting": meta["seconds"],
            "frames_per_s": n / meta["seconds"],
            # steady state: without the worker start-up that ends with the first batch
            "frames_per_s_steady": (n - meta["first_batch_frames"])
            / max(meta["seconds"] - meta["first_batch_seconds"], 1e-9),
            "disk_bytes_per_1000_frames": folder_bytes(path / "storage") / n * 1000,
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def bench_trifinger_render(task: str, labels: bool, steps: int = 300, reps: int = 3) -> float:
    env = TriFingerEnv(task, labels=labels)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, 9).astype(np.float32))
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", choices=ENV_NAMES, default=list(ENV_NAMES))
    parser.add_argument("--frames", type=int, default=10000, help="frames per measurement")
    parser.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_envs.json")
    args = parser.parse_args()

    results: dict = {"load_average_before": os.getloadavg(), "date": time.strftime("%Y-%m-%d %H:%M:%S"), "envs": {}}
    print(f"{'env':<16} {'workers':>7} {'frames/s':>10} {'steady':>8} {'MB / 1000 frames':>17}")
    for env in args.envs:
        rows = []
        for w in args.workers:
            r = bench_collect(env, args.frames, w)
            rows.append(r)
            print(
                f"{env:<16} {w:>7} {r['frames_per_s']:>10.0f} {r['frames_per_s_steady']:>8.0f} "
                f"{r['disk_bytes_per_1000_frames'] / 1e6:>17.1f}"
            )
        results["envs"][env] = {"collect": rows}
        if env.startswith("trifinger"):
            task = env.split("_")[1]
            render = {"labels": bench_trifinger_render(task, True), "rgb_only": bench_trifinger_render(task, False)}
            results["envs"][env]["render_loop_frames_per_s"] = render
            print(
                f"{'':<16} render loop, 1 worker: {render['labels']:.0f} frames/s with labels, "
                f"{render['rgb_only']:.0f} RGB only"
            )
    results["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
