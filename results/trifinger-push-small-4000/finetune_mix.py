"""Fine-tune a trained TriFinger Push run on its random-policy split and contact-rich data, half
of each batch from each (the whole model: dVAE, slots, decoder and heads, with the run's loss).

    python results/trifinger-push-small-4000/finetune_mix.py RUN MIX_TRAIN OUT [STEPS]

RUN: a run folder of ``recipes/train.py experiment=push_cpu``; MIX_TRAIN: a dataset folder of
``collect_expert_mix.py``; OUT: a run folder that ``recipes/fit_heads.py`` and ``recipes/plan.py`` read.
"""

from __future__ import annotations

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
from torchrl_compas.training.checkpoint import LATEST, load_checkpoint, save_checkpoint
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.helpers import (
    action_spec_of,
    build_model,
    clip_grad_norm_per_group,
    make_optimizer,
    step_losses,
)

run, mix_path, out = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
steps = int(sys.argv[4]) if len(sys.argv) > 4 else 1500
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
    terms, loss = step_losses(loss_fn, batch)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    clip_grad_norm_per_group(optimizer, cfg.optim.grad_clip)
    optimizer.step()
    scheduler.step()
    losses.append(float(loss))
out.mkdir(parents=True, exist_ok=True)
shutil.copy2(run / "config.yaml", out / "config.yaml")
state = {k: v for k, v in saved.items() if k not in ("optimizer", "scheduler", "rng")}
state["model"] = world_model.eval().state_dict()
state["command"] = list(saved.get("command", [])) + [" ".join(["python", *sys.argv])]
save_checkpoint(out / LATEST, state)
report = {"run": str(run), "mix": str(mix_path), "steps": steps, "lr": schedule.lr, "batch": [half, half],
          "loss_first_50": sum(losses[:50]) / 50, "loss_last_50": sum(losses[-50:]) / 50,
          "wall_s": round(time.perf_counter() - t0, 1)}  # fmt: skip
(out / "finetune.json").write_text(json.dumps(report, indent=2))
print(json.dumps(report))
