"""Train the paper Pong preset for a few minutes on a GPU and print throughput, memory and the
collapse diagnostics (issue 11, point 7). Not a test and never needed for CI.

    python benchmarks/bench_gpu_train.py                        # CUDA, bf16, batch 128, 5 minutes
    python benchmarks/bench_gpu_train.py --minutes 2 --batch 64
    python benchmarks/bench_gpu_train.py --device cpu --preset tiny --minutes 0.2 --episodes 8   # smoke run

It collects a small random-policy Pong split into ``--data`` (or reuses one), trains with the
CPU main job's learning aids (dVAE warm start with the codebook term, memory LayerNorm, slot
positions at token scale; ``--paper`` turns the aids off) and prints one JSON line per
validation: samples/s, peak GPU memory, and :func:`torchrl_compas.metrics.diagnostics.diagnose`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from types import SimpleNamespace

import torch

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.metrics.diagnostics import collapse_warnings, diagnose
from torchrl_compas.training.helpers import action_spec_of, make_optimizer
from torchrl_compas.training.loop import train_step
from torchrl_compas.training.schedules import cosine_tau, linear_fade


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--preset", default="paper_pong", choices=("paper_pong", "tiny"))
    p.add_argument("--minutes", type=float, default=5.0)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--episodes", type=int, default=200, help="train episodes (eval: a quarter)")
    p.add_argument("--data", type=Path, default=Path("data/bench-gpu"))
    p.add_argument("--precision", default="bf16", choices=("bf16", "fp32"))
    p.add_argument("--paper", action="store_true", help="no learning aids: the paper's settings")
    p.add_argument("--every", type=int, default=200, help="steps between diagnostics")
    args = p.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("No CUDA device here: pass --device cpu for a smoke run.")

    size = 64 if args.preset == "paper_pong" else 16
    splits = {}
    for split, episodes, seed in (("train", args.episodes, 0), ("eval", max(4, args.episodes // 4), 1)):
        path = args.data / f"pong-{size}px" / f"{split}-{episodes}x100"
        if not (path / "metadata.json").exists():
            collect_dataset("pong", path, episodes=episodes, steps=100, seed=seed, image_size=size, workers=2)
        splits[split] = load_dataset(path, horizon=1, batch_size=args.batch, env="pong")

    cfg = COMPASConfig.paper_pong() if args.preset == "paper_pong" else COMPASConfig.tiny()
    if args.paper:
        cfg.slots.position_std, cfg.transformer.memory_norm = 0.02, False
    torch.manual_seed(0)
    wm = make_compas_world_model(cfg, action_spec_of(splits["train"])).to(device)
    loss_fn = COMPASLoss(wm, codebook_coef=0.0 if args.paper else 0.01).to(device)
    warm, codebook_steps, tau_steps = (0, 0, 30_000) if args.paper else (800, 500, 800)
    schedule = SimpleNamespace(dvae_lr=1e-3, lr=3e-4, warmup_steps=200, lr_schedule="constant", dvae_warmup_steps=warm)
    opt, scheduler = make_optimizer(wm, schedule)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.precision == "bf16")
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    end = time.perf_counter() + 60 * args.minutes
    step, samples, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() < end:
        wm.tokenizer.set_tau(cosine_tau(step, 1.0, 0.1, tau_steps))
        if codebook_steps:
            loss_fn.codebook_coef = 0.01 * linear_fade(step, codebook_steps)
        batch = splits["train"].sample_transitions().reshape(-1).to(device)
        _, loss = train_step(loss_fn, batch, opt, scheduler, dvae_only=step < warm, grad_clip=1.0, autocast=autocast)
        step += 1
        samples += args.batch
        if step % args.every == 0 or time.perf_counter() >= end:
            if device.type == "cuda":
                torch.cuda.synchronize()
            elapsed = time.perf_counter() - t0
            d = diagnose(wm, splits["eval"], device=device)
            row = {
                "step": step,
                "device": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
                "samples_per_s": samples / elapsed,
                "peak_memory_gib": torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None,
                "loss": float(loss),
                **d,
                "warnings": collapse_warnings(d),
            }
            print(json.dumps(row), flush=True)
            samples, t0 = 0, time.perf_counter()


if __name__ == "__main__":
    main()
