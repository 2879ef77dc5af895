"""Speed and FLOPs of the COMPAS model on CPU (paper Pong config by default).

    python benchmarks/bench_model.py                 # all three measurements
    python benchmarks/bench_model.py --skip-uncached # without the slow no-cache reference

(a) training samples/s at batch 32 (loss forward + backward + Adam step), fp32 and bf16 autocast;
(b) one-step prediction frames/s at batch 16 (generate the next tokens, re-encode them into slots),
    with the key/value cache (eager, and with the decode step through torch.compile's C++
    wrapper) and without it (the prefix recomputed at every position);
(c) training FLOPs per sample (``torch.utils.flop_counter``: matmuls and convolutions).

Medians over repeated runs; the table is printed and saved as JSON. Not a test: run it on a quiet
machine (the JSON records the load average).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch.utils.flop_counter import FlopCounterMode
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model

PRESETS = {
    "paper_pong": COMPASConfig.paper_pong,
    "paper_trifinger": COMPASConfig.paper_trifinger,
    "tiny": COMPASConfig.tiny,
}


def make_batch(cfg: COMPASConfig, b: int) -> TensorDict:
    s = cfg.tokenizer.image_size
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
            "action": torch.eye(6)[torch.randint(0, 6, (b,))],
            ("next", "pixels"): torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
        },
        batch_size=[b],
    )


def timed(fn, warmup: int, reps: int) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_training(cfg, batch: int, bf16: bool, reps: int, compile_model: bool) -> dict:
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6))
    if compile_model:
        wm.compile_networks(dynamic=False)
    loss_fn = COMPASLoss(wm)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=1e-4)
    td = make_batch(cfg, batch)

    def step():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = loss_fn(td)
            loss = out["loss_reconstruction"] + out["loss_current_tokens"] + out["loss_next_tokens"]
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()

    times = timed(step, warmup=2, reps=reps)
    med = statistics.median(times)
    return {"batch": batch, "median_s": med, "samples_per_s": batch / med, "times_s": times}


def bench_prediction(cfg, batch: int, reps: int, uncached_reps: int, compile_step: bool = True) -> dict:
    """One-step prediction (next tokens + re-encoded slots) with the cache (eager, and with the
    compiled decode step) and without it, on the same model and inputs; the runs are interleaved
    so that machine noise hits all of them."""
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6)).eval()
    td = wm.encode(make_batch(cfg, batch).select("pixels", "action"))
    step_td = td.select("slots", "action")

    def predict(use_cache: bool, compiled: bool = False):
        wm.transition.use_cache = use_cache
        wm.transition.compile = compiled
        with torch.no_grad():
            return wm(step_td.copy())

    predict(True)  # warm-up
    if compile_step:
        t0 = time.perf_counter()
        predict(True, True)  # compiles
        compile_s = time.perf_counter() - t0
    cached, compiled, uncached = [], [], []
    for r in range(max(reps, uncached_reps)):
        if r < reps:
            cached.extend(timed(lambda: predict(True), warmup=0, reps=1))
            if compile_step:
                compiled.extend(timed(lambda: predict(True, True), warmup=0, reps=1))
        if r < uncached_reps:
            uncached.extend(timed(lambda: predict(False), warmup=0, reps=1))
    out = {"cached": {"batch": batch, "median_s": statistics.median(cached), "times_s": cached}}
    out["cached"]["frames_per_s"] = batch / out["cached"]["median_s"]
    if compiled:
        med = statistics.median(compiled)
        out["compiled"] = {"batch": batch, "median_s": med, "times_s": compiled, "frames_per_s": batch / med}
        out["compiled"]["first_call_s"] = compile_s
        tokens = predict(True, True)["next", "tokens"]
        out["compiled"]["equals_eager_cache"] = bool(tokens.equal(predict(True)["next", "tokens"]))
    if uncached:
        out["uncached"] = {"batch": batch, "median_s": statistics.median(uncached), "times_s": uncached}
        out["uncached"]["frames_per_s"] = batch / out["uncached"]["median_s"]
        out["cache_speedup"] = out["uncached"]["median_s"] / out["cached"]["median_s"]
        if compiled:
            out["compiled_cache_speedup"] = out["uncached"]["median_s"] / out["compiled"]["median_s"]
        same = predict(True)["next", "tokens"].equal(predict(False)["next", "tokens"])
        out["cached_equals_uncached"] = bool(same)
    return out


class _GlobalOnly:
    parents = {"Global"}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def training_flops_per_sample(cfg, batch: int = 4) -> float:
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6))
    loss_fn = COMPASLoss(wm)
    td = make_batch(cfg, batch)
    counter = FlopCounterMode(display=False)
    # Global totals only: the per-module tracker trips over slot attention's no-grad iterations.
    counter.mod_tracker = _GlobalOnly()
    with counter:
        out = loss_fn(td)
        (out["loss_reconstruction"] + out["loss_current_tokens"] + out["loss_next_tokens"]).backward()
    return counter.get_total_flops() / batch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", choices=sorted(PRESETS), default="paper_pong")
    parser.add_argument("--train-batch", type=int, default=32)
    parser.add_argument("--predict-batch", type=int, default=16)
    parser.add_argument("--reps", type=int, default=7, help="timed repetitions per training figure")
    parser.add_argument("--predict-reps", type=int, default=7)
    parser.add_argument("--uncached-reps", type=int, default=3)
    parser.add_argument("--skip-uncached", action="store_true")
    parser.add_argument("--skip-compiled-step", action="store_true", help="do not time the torch.compile'd decode step")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd training")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_model.json")
    args = parser.parse_args()
    cfg = PRESETS[args.preset]()

    results: dict = {
        "preset": args.preset,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "load_average_before": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    results["train_fp32"] = bench_training(cfg, args.train_batch, False, args.reps, False)
    results["train_bf16"] = bench_training(cfg, args.train_batch, True, args.reps, False)
    if args.compile:
        results["train_bf16_compiled"] = bench_training(cfg, args.train_batch, True, args.reps, True)
    pred = bench_prediction(
        cfg,
        args.predict_batch,
        args.predict_reps,
        0 if args.skip_uncached else args.uncached_reps,
        compile_step=not args.skip_compiled_step,
    )
    results["predict_cached"] = pred["cached"]
    if "compiled" in pred:
        results["predict_cached_compiled"] = pred["compiled"]
    if not args.skip_uncached:
        results["predict_uncached"] = pred["uncached"]
        results["cache_speedup"] = pred["cache_speedup"]
        results["cached_equals_uncached"] = pred["cached_equals_uncached"]
        if "compiled" in pred:
            results["compiled_cache_speedup"] = pred["compiled_cache_speedup"]
    results["train_gflop_per_sample"] = training_flops_per_sample(cfg) / 1e9
    results["load_average_after"] = os.getloadavg()

    rows = [
        ("training fp32", f"{results['train_fp32']['samples_per_s']:.1f} samples/s", f"batch {args.train_batch}"),
        (
            "training bf16 autocast",
            f"{results['train_bf16']['samples_per_s']:.1f} samples/s",
            f"batch {args.train_batch}",
        ),
    ]
    if args.compile:
        rows.append(("training bf16 + compile", f"{results['train_bf16_compiled']['samples_per_s']:.1f} samples/s", ""))
    rows.append(
        (
            "1-step prediction, cache",
            f"{results['predict_cached']['frames_per_s']:.1f} frames/s",
            f"batch {args.predict_batch}",
        )
    )
    if "predict_cached_compiled" in results:
        c = results["predict_cached_compiled"]
        same = "same tokens" if c["equals_eager_cache"] else "TOKENS DIFFER"
        rows.append(
            (
                "1-step prediction, cache + compile",
                f"{c['frames_per_s']:.1f} frames/s",
                f"{same}; first call {c['first_call_s']:.0f} s",
            )
        )
    if not args.skip_uncached:
        rows.append(
            (
                "1-step prediction, no cache",
                f"{results['predict_uncached']['frames_per_s']:.2f} frames/s",
                f"batch {args.predict_batch}",
            )
        )
        same = "same tokens" if results["cached_equals_uncached"] else "TOKENS DIFFER"
        rows.append(("cache speed-up", f"{results['cache_speedup']:.1f}x", same))
        if "compiled_cache_speedup" in results:
            rows.append(("cache + compile speed-up", f"{results['compiled_cache_speedup']:.1f}x", "vs eager, no cache"))
    rows.append(("training FLOPs", f"{results['train_gflop_per_sample']:.2f} GFLOP/sample", "fwd + bwd"))
    width = max(len(r[0]) for r in rows)
    print(f"COMPAS {args.preset} on CPU ({results['threads']} threads, torch {results['torch']})")
    for name, value, note in rows:
        print(f"  {name:<{width}}  {value:>22}  {note}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
