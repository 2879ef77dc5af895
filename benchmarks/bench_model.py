"""Speed and FLOPs of the COMPAS model on CPU (paper Pong config by default).

    python benchmarks/bench_model.py                       # every measurement
    python benchmarks/bench_model.py --skip-uncached       # without the slow no-cache reference
    python benchmarks/bench_model.py --predict-batches 16  # prediction at batch 16 only

(a) training samples/s at batch 32 (loss forward + backward + Adam step), fp32 and bf16 autocast,
    with the achieved GFLOP/s beside this machine's fp32 ceiling (a large fp32 matmul timed in
    the same run) and their ratio;
(b) token prediction frames/s at each ``--predict-batches`` (16, 64, 256: evaluation ranks the
    pool in batches, planners predict their candidates at once) and horizon (1 step: next
    tokens re-encoded into slots; 10 steps: ``world_model.rollout``), eager with the key/value
    cache and with the decode step through torch.compile's C++ wrapper; at the first batch also
    without the cache (the prefix recomputed at every position);
    the same with the parallel decoder (``TransformerConfig.parallel``: one pass per frame, not one
    per token);
(c) the decode loop's limit: time per generated token per layer against the dispatch floor
    (the kernels a token's layer launches, counted by the profiler, times the cost of launching
    one tiny kernel);
(d) training FLOPs per sample (``torch.utils.flop_counter``: matmuls and convolutions).

Medians over repeated runs; the table is printed and saved as JSON. Not a test: run it on a quiet
machine (the JSON records the load average).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torch.utils._python_dispatch import TorchDispatchMode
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


def bench_prediction(
    cfg, batch: int, horizon: int, reps: int, uncached_reps: int = 0, compile_step: bool = True
) -> dict:
    """Token prediction ``horizon`` steps ahead at ``batch`` (``world_model.rollout``: tokens
    generated, re-encoded into slots, the next step from those), with the key/value cache eager
    and with the compiled decode step, and (``uncached_reps > 0``) without the cache, on the same
    model and inputs. The runs are interleaved so that machine noise hits all of them; frames/s
    counts every predicted frame (``batch * horizon`` a call)."""
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6)).eval()
    start = wm.encode(make_batch(cfg, batch).select("pixels")).select("slots")
    actions = torch.eye(6)[torch.randint(0, 6, (batch, horizon))]

    def predict(use_cache: bool, compiled: bool = False):
        wm.transition.use_cache = use_cache
        wm.transition.compile = compiled
        return wm.rollout(start.copy(), actions)

    predict(True)  # warm-up
    compile_s = None
    if compile_step:
        t0 = time.perf_counter()
        predict(True, True)  # compiles
        compile_s = time.perf_counter() - t0
    runs: dict[str, list[float]] = {"cached": [], "compiled": [], "uncached": []}
    for r in range(max(reps, uncached_reps)):
        if r < reps:
            runs["cached"].extend(timed(lambda: predict(True), warmup=0, reps=1))
            if compile_step:
                runs["compiled"].extend(timed(lambda: predict(True, True), warmup=0, reps=1))
        if r < uncached_reps:
            runs["uncached"].extend(timed(lambda: predict(False), warmup=0, reps=1))
    out: dict = {"batch": batch, "horizon": horizon}
    for name, times in runs.items():
        if times:
            med = statistics.median(times)
            out[name] = {"median_s": med, "times_s": times, "frames_per_s": batch * horizon / med}
    reference = predict(True)["tokens"]
    if compile_step:
        out["compiled"]["first_call_s"] = compile_s
        out["compiled"]["equals_eager_cache"] = bool(predict(True, True)["tokens"].equal(reference))
    if uncached_reps:
        out["cache_speedup"] = out["uncached"]["median_s"] / out["cached"]["median_s"]
        out["cached_equals_uncached"] = bool(predict(False)["tokens"].equal(reference))
    return out


def bench_parallel_prediction(cfg, batch: int, horizon: int, reps: int) -> dict:
    """Token prediction as :func:`bench_prediction`, with the parallel decoder (the same network,
    ``TransformerConfig.parallel``): one decoder pass per predicted frame."""
    cfg = dataclasses.replace(cfg, transformer=dataclasses.replace(cfg.transformer, parallel=True))
    r = bench_prediction(cfg, batch, horizon, reps, compile_step=False)  # generate ignores the cache
    return {"batch": batch, "horizon": horizon, **r["cached"]}


def matmul_ceiling(n: int = 2048, reps: int = 7) -> dict:
    """This machine's practical fp32 ceiling at the current thread count: GFLOP/s of an
    ``[n, n] @ [n, n]`` matmul (``2 n^3`` FLOPs), the median of ``reps``."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    times = timed(lambda: torch.mm(a, b), warmup=2, reps=reps)
    med = statistics.median(times)
    return {"n": n, "median_s": med, "gflop_per_s": 2 * n**3 / med / 1e9, "times_s": times}


class _CountOps(TorchDispatchMode):
    """Counts the ATen kernels that reach dispatch (after autograd and composite decompositions)."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.count += 1
        return func(*args, **(kwargs or {}))


def decode_limit(cfg, batch: int, reps: int) -> dict:
    """The eager cached decode loop against its dispatch floor at ``batch``: seconds per generated
    token per layer (one frame's ``generate``, divided by tokens x layers), the kernels a token's
    layer launches, and those kernels times the median cost of one tiny kernel (``torch.add`` of
    two ``[batch, width]`` tensors into a preallocated output)."""
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, OneHot(6)).eval()
    slots = wm.encode(make_batch(cfg, batch).select("pixels"))["slots"]
    action = torch.eye(6)[torch.randint(0, 6, (batch,))]
    transformer = wm.transformer
    tokens, layers = transformer.transformer.num_tokens, len(transformer.transformer.blocks)

    def generate():
        with torch.no_grad():
            return transformer.generate(slots, action, use_cache=True)

    med = statistics.median(timed(generate, warmup=1, reps=reps))
    with _CountOps() as counter:
        generate()
    x, y = torch.randn(batch, cfg.transformer.width), torch.empty(batch, cfg.transformer.width)
    n = 2000
    per_kernel = statistics.median(timed(lambda: [torch.add(x, x, out=y) for _ in range(n)], warmup=1, reps=5)) / n
    per_token_layer = med / (tokens * layers)
    kernels = counter.count / (tokens * layers)
    return {
        "batch": batch,
        "generate_s": med,
        "tokens": tokens,
        "layers": layers,
        "s_per_token_layer": per_token_layer,
        "kernels_per_token_layer": kernels,
        "s_per_tiny_kernel": per_kernel,
        "floor_s_per_token_layer": kernels * per_kernel,
        "over_floor": per_token_layer / (kernels * per_kernel),
    }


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
    parser.add_argument("--predict-batches", type=int, nargs="+", default=[16, 64, 256])
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 10], help="prediction steps ahead")
    parser.add_argument("--reps", type=int, default=7, help="timed repetitions per training figure")
    parser.add_argument("--predict-reps", type=int, default=5)
    parser.add_argument("--uncached-reps", type=int, default=3, help="at the first batch and horizon only")
    parser.add_argument("--skip-uncached", action="store_true")
    parser.add_argument("--skip-compiled-step", action="store_true", help="do not time the torch.compile'd decode step")
    parser.add_argument(
        "--skip-bf16", action="store_true", help="no bf16 training (emulated, slow, on CPUs without bf16 units)"
    )
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd training")
    parser.add_argument("--skip-parallel", action="store_true", help="do not time the parallel decoder's prediction")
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
    results["matmul_ceiling"] = matmul_ceiling()
    ceiling = results["matmul_ceiling"]["gflop_per_s"]
    results["train_gflop_per_sample"] = training_flops_per_sample(cfg) / 1e9

    args.out.parent.mkdir(parents=True, exist_ok=True)

    def row(name: str, value: str, note: str = "") -> None:
        """Print a figure as it is measured and rewrite ``--out`` with everything so far: a long
        run shows its progress, and one cut off keeps what it measured."""
        print(f"  {name:<36}  {value:>22}  {note}", flush=True)
        results["load_average_after"] = os.getloadavg()
        args.out.write_text(json.dumps(results, indent=2))

    print(f"COMPAS {args.preset} on CPU ({results['threads']} threads, torch {results['torch']})", flush=True)
    row("fp32 ceiling (2048^3 matmul)", f"{ceiling:.1f} GFLOP/s")
    trainings = [("train_fp32", "training fp32", False, False)]
    if not args.skip_bf16:
        trainings.append(("train_bf16", "training bf16 autocast", True, False))
    if args.compile:
        trainings.append(("train_fp32_compiled", "training fp32 + compile", False, True))
    for key, label, bf16, compiled in trainings:
        r = results[key] = bench_training(cfg, args.train_batch, bf16, args.reps, compiled)
        r["gflop_per_s"] = r["samples_per_s"] * results["train_gflop_per_sample"]
        r["of_ceiling"] = r["gflop_per_s"] / ceiling
        note = f"batch {args.train_batch}; {r['gflop_per_s']:.1f} GFLOP/s = {r['of_ceiling']:.0%} of the ceiling"
        row(label, f"{r['samples_per_s']:.1f} samples/s", note)
    results["predict"] = []
    for i, batch in enumerate(args.predict_batches):
        for j, horizon in enumerate(args.horizons):
            uncached = args.uncached_reps if (i, j) == (0, 0) and not args.skip_uncached else 0
            r = bench_prediction(cfg, batch, horizon, args.predict_reps, uncached, not args.skip_compiled_step)
            results["predict"].append(r)
            where = f"batch {batch}, {horizon} step{'s' if horizon > 1 else ''}"
            row(f"prediction, {where}", f"{r['cached']['frames_per_s']:.1f} frames/s", "KV cache")
            if "compiled" in r:
                same = "same tokens" if r["compiled"]["equals_eager_cache"] else "TOKENS DIFFER"
                note = f"{same}; first call {r['compiled']['first_call_s']:.0f} s"
                row("  ... compiled decode step", f"{r['compiled']['frames_per_s']:.1f} frames/s", note)
            if "uncached" in r:
                same = "same tokens" if r["cached_equals_uncached"] else "TOKENS DIFFER"
                note = f"cache speed-up {r['cache_speedup']:.1f}x, {same}"
                row("  ... no cache", f"{r['uncached']['frames_per_s']:.2f} frames/s", note)
            if not args.skip_parallel:
                p = bench_parallel_prediction(cfg, batch, horizon, args.predict_reps)
                results.setdefault("predict_parallel", []).append(p)
                note = f"{p['frames_per_s'] / r['cached']['frames_per_s']:.0f}x the KV cache"
                row("  ... parallel decoder", f"{p['frames_per_s']:.1f} frames/s", note)
    for batch in args.predict_batches:
        d = decode_limit(cfg, batch, args.predict_reps)
        results.setdefault("decode_limit", []).append(d)
        note = (f"{d['kernels_per_token_layer']:.0f} kernels x {d['s_per_tiny_kernel'] * 1e6:.1f} us = "
                f"{d['floor_s_per_token_layer'] * 1e6:.0f} us floor ({d['over_floor']:.1f}x)")  # fmt: skip
        row(f"decode, batch {batch}", f"{d['s_per_token_layer'] * 1e6:.0f} us/token/layer", note)
    row("training FLOPs", f"{results['train_gflop_per_sample']:.2f} GFLOP/sample", "fwd + bwd")
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
