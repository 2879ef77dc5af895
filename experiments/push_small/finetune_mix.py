"""Does fine-tuning on contact-rich data teach a trained TriFinger Push run what a push does?
Fine-tune it on its random-policy split and contact-rich data, half of each batch from each (the
whole model: dVAE, slots, decoder and heads, with the run's loss).

    python experiments/push_small/finetune_mix.py RUN MIX_TRAIN OUT [--steps 1500]

RUN: a run folder of ``recipes/train.py experiment=push_cpu``; MIX_TRAIN: a dataset folder of
``collect_expert_mix.py``; OUT: a run folder that ``recipes/fit_heads.py`` and ``recipes/plan.py``
read. Each step is ``torchrl_compas.training.loop.train_step``.

Outputs: OUT (checkpoint, config) and ``OUT/finetune.json`` (the losses; also on stdout), kept
with the fine-tuned run's heads and plans in ``results/trifinger-push-small-4000/finetune-expert-mix/``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import torch
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from torchrl_compas.data import load_dataset
from torchrl_compas.io.checkpoint import LATEST, load_checkpoint, save_checkpoint
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.helpers import action_spec_of, build_model, make_optimizer
from torchrl_compas.training.loop import train_step


def finetune(run: Path, mix_path: Path, out: Path, steps: int = 1500, command: str = "") -> dict:
    """Fine-tune ``run`` for ``steps`` steps, write ``out`` and return the report; ``command`` is
    appended to the checkpoint's command history."""
    saved = load_checkpoint(run / LATEST)
    cfg = OmegaConf.create(saved["config"])
    half = cfg.optim.batch_size // 2
    random_split = load_dataset(dataset_path(saved["config"], "train"), horizon=1, batch_size=half)
    mix = load_dataset(mix_path, horizon=1, batch_size=half)
    world_model, loss_fn, _ = build_model(cfg, action_spec_of(random_split))
    world_model.load_state_dict(saved["model"])
    world_model.tokenizer.set_tau(cfg.optim.tau_end)
    loss_fn.codebook_coef = 0.0  # faded out in the run
    schedule = SimpleNamespace(lr=2e-4, dvae_lr=2e-4, warmup_steps=50, lr_schedule="cosine", dvae_warmup_steps=0)
    optimizer, scheduler = make_optimizer(world_model, schedule, total_steps=steps)
    torch.manual_seed(0)
    t0, losses = time.perf_counter(), []
    world_model.train()
    for _ in tqdm(range(steps), desc="fine-tune", dynamic_ncols=True, mininterval=5):
        batch = torch.cat([random_split.sample_transitions().reshape(-1), mix.sample_transitions().reshape(-1)])
        _, loss = train_step(loss_fn, batch, optimizer, scheduler, grad_clip=cfg.optim.grad_clip)
        losses.append(float(loss))
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(run / "config.yaml", out / "config.yaml")
    state = {k: v for k, v in saved.items() if k not in ("optimizer", "scheduler", "rng")}
    state["model"] = world_model.eval().state_dict()
    state["command"] = list(saved.get("command", [])) + [command]
    save_checkpoint(out / LATEST, state)
    report = {"run": str(run), "mix": str(mix_path), "steps": steps, "lr": schedule.lr, "batch": [half, half],
              "loss_first_50": sum(losses[:50]) / 50, "loss_last_50": sum(losses[-50:]) / 50,
              "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
    (out / "finetune.json").write_text(json.dumps(report, indent=2))
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run folder of recipes/train.py experiment=push_cpu")
    parser.add_argument("mix_train", type=Path, help="a dataset folder of collect_expert_mix.py (its train split)")
    parser.add_argument("out", type=Path, help="the run folder to write")
    parser.add_argument("--steps", type=int, default=1500, help="fine-tuning steps")
    args = parser.parse_args(argv)
    words = sys.argv[1:] if argv is None else list(argv)
    command = " ".join(["python", sys.argv[0] if argv is None else __file__, *words])
    print(json.dumps(finetune(args.run, args.mix_train, args.out, args.steps, command)))


if __name__ == "__main__":
    main()
