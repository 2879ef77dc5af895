"""The main job's dVAE warm start alone, per seed: does the tokenizer keep the five 2D Shapes
objects apart (one foreground token each)?

    python experiments/dvae_seeds.py --seeds 0 1 2 3 4 [--codebook-steps 500] [--steps 800]

Replicates ``recipes/train.py``'s first ``dvae_warmup_steps`` (experiment=quick): the same
model init, per-step batch and noise seeds, optimiser groups and schedules, then reports
``fg_tokens_distinct`` and ``fg_reconstruction_mse`` of ``diagnose`` on the eval split.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.data import load_dataset
from torchrl_compas.metrics.diagnostics import diagnose
from torchrl_compas.training.helpers import action_spec_of, clip_grad_norm_per_group, make_optimizer, step_seed
from torchrl_compas.training.schedules import cosine_tau, linear_fade


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=800, help="dVAE warm-start steps")
    p.add_argument("--total", type=int, default=2800, help="the run's length (the cosine schedule's)")
    p.add_argument("--codebook-coef", type=float, default=0.01)
    p.add_argument("--codebook-steps", type=int, default=500)
    p.add_argument("--tau-steps", type=int, default=800)
    p.add_argument("--data", default="data/shapes-20px")
    p.add_argument("--report-every", type=int, default=0, help="also report every this many steps")
    p.add_argument("--out", default=None, help="append one JSON line per seed (and report) to this file")
    args = p.parse_args()
    torch.set_num_threads(1)
    train = load_dataset(f"{args.data}/train-1000x100-seed0", horizon=1, batch_size=64, env="shapes")
    held_out = load_dataset(f"{args.data}/eval-200x100-seed1", horizon=1, batch_size=64, env="shapes")
    for seed in args.seeds:
        t0 = time.perf_counter()
        torch.manual_seed(seed)
        wm = make_compas_world_model(COMPASConfig.small(image_size=20), action_spec_of(train))
        loss_fn = COMPASLoss(wm, codebook_coef=args.codebook_coef)
        o = argparse.Namespace(dvae_lr=1e-3, lr=5e-4, warmup_steps=200, lr_schedule="cosine",
                               dvae_warmup_steps=args.steps)  # fmt: skip
        opt, sched = make_optimizer(wm, o, args.total)
        for step in range(args.steps):
            wm.tokenizer.set_tau(cosine_tau(step, 1.0, 0.1, args.tau_steps))
            torch.manual_seed(step_seed(seed, step))
            batch = train.sample_transitions().reshape(-1)
            torch.manual_seed(step_seed(seed, step, stream=1))
            loss_fn.codebook_coef = args.codebook_coef * linear_fade(step, args.codebook_steps)
            out = loss_fn.tokenizer_losses(batch)
            loss = sum(v for k, v in out.items() if k.startswith("loss_"))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            clip_grad_norm_per_group(opt, 1.0)
            opt.step()
            sched.step()
            done = step + 1
            if done == args.steps or (args.report_every and done % args.report_every == 0):
                report(wm, held_out, {"seed": seed, "step": done, **vars(args), "seconds": time.perf_counter() - t0},
                       args.out)  # fmt: skip


def report(wm, held_out, row: dict, out: str | None) -> None:
    d = diagnose(wm, held_out, generate=False)
    row.update({k: d[k] for k in ("fg_tokens_distinct", "fg_reconstruction_mse", "tokens_distinct")})
    print(json.dumps(row), flush=True)
    if out:
        with open(out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
