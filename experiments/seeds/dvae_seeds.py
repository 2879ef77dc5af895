"""The main job's dVAE warm start alone, per seed: does the tokenizer keep the five 2D Shapes
objects apart (one foreground token each)?

    python experiments/seeds/dvae_seeds.py --seeds 0 1 2 3 4 [--codebook-steps 500] [--steps 800]

Replicates ``recipes/train.py``'s first ``dvae_warmup_steps`` (experiment=quick): the same
model init, per-step batch and noise seeds, optimiser groups and schedules (``schedule_step``),
the same step (``train_step``), then reports ``fg_tokens_distinct`` and ``fg_reconstruction_mse``
of ``diagnose`` on the eval split, one JSON line per seed (and report).

Outputs: stdout and ``--out``: ``results/binding/dvae.jsonl`` and ``dvae-data2.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import time
from types import SimpleNamespace

import torch

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.data import load_dataset
from torchrl_compas.metrics.diagnostics import diagnose
from torchrl_compas.training.helpers import action_spec_of, make_optimizer, step_seed
from torchrl_compas.training.loop import schedule_step, train_step


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="the runs' seeds")
    p.add_argument("--steps", type=int, default=800, help="dVAE warm-start steps")
    p.add_argument("--total", type=int, default=2800, help="the run's length (the cosine schedule's)")
    p.add_argument("--codebook-coef", type=float, default=0.01, help="the codebook term's initial weight")
    p.add_argument("--codebook-steps", type=int, default=500, help="steps over which the codebook term fades out")
    p.add_argument("--tau-steps", type=int, default=800, help="steps of the Gumbel temperature's cosine (1 to 0.1)")
    p.add_argument("--data", type=str, default="data/shapes-20px", help="the 20 px Shapes data folder")
    p.add_argument("--report-every", type=int, default=0, help="also report every this many steps")
    p.add_argument("--out", type=str, default=None, help="append one JSON line per seed (and report) to this file")
    args = p.parse_args(argv)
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
        schedule = SimpleNamespace(tau_start=1.0, tau_end=0.1, tau_steps=args.tau_steps,
                                   codebook_coef=args.codebook_coef, codebook_steps=args.codebook_steps,
                                   dvae_warmup_steps=args.steps, slot_decoder_warmup_steps=0)  # fmt: skip
        for step in range(args.steps):
            schedule_step(wm, loss_fn, step, schedule)
            torch.manual_seed(step_seed(seed, step))
            batch = train.sample_transitions().reshape(-1)
            torch.manual_seed(step_seed(seed, step, stream=1))
            train_step(loss_fn, batch, opt, sched, dvae_only=True, grad_clip=1.0)
            done = step + 1
            if done == args.steps or (args.report_every and done % args.report_every == 0):
                report(wm, held_out, {"seed": seed, "step": done, **vars(args), "seconds": time.perf_counter() - t0},
                       args.out)  # fmt: skip


def report(wm, held_out, row: dict, out: str | None) -> None:
    """Add ``diagnose``'s token counts to ``row``, print it and append it to ``out``."""
    d = diagnose(wm, held_out, generate=False)
    row.update({k: d[k] for k in ("fg_tokens_distinct", "fg_reconstruction_mse", "tokens_distinct")})
    print(json.dumps(row), flush=True)
    if out:
        with open(out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
