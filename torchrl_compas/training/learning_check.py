"""The learning check: a small COMPAS trained for a few minutes on 2D Shapes with two objects, the
CPU main job's recipe in miniature. ``tests/test_learning.py`` asserts it beats the copy baseline
(and binds its objects); ``experiments/seeds/learning_seeds.py`` runs it at other seeds and slot
settings.

    train, held_out = two_object_splits(Path("/tmp/learning"))   # collected once, about a minute
    world_model = train_small_compas(train, STEPS, seed=0)        # 6-8 minutes at one thread
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch

from torchrl_compas.config import COMPASConfig, TransformerConfig
from torchrl_compas.data import COMPASDataset, collect_dataset, load_dataset
from torchrl_compas.modules import COMPASWorldModel, make_compas_world_model
from torchrl_compas.objectives import COMPASLoss
from torchrl_compas.training.helpers import action_spec_of, make_optimizer
from torchrl_compas.training.loop import train_step
from torchrl_compas.training.schedules import cosine_tau, linear_fade

STEPS = 850
"""The check's steps after the dVAE warm start: shorter schedules fail at some seed (650 at seed 4
of 0-4, ``results/learning-test/``)."""
WARM = 400
"""The check's dVAE warm-start steps: with 250, seed 1 predicts empty frames."""

SLOTS = {"num_slots": 4, "fixed_keys": True, "key_position": 0.0, "init": "farthest"}
"""The main job's slot attention: fixed keys of the token ids, farthest-point starting slots, K = 4
(the two objects, the background and a spare that splits the background)."""


def two_object_splits(root: Path) -> tuple[COMPASDataset, COMPASDataset]:
    """The check's data under ``root``: 2D Shapes with two objects at 20 px, 300 x 30 train and
    100 x 10 held-out episodes, loaded as one-step transitions in batches of 64."""
    two = {"num_objects": 2}
    train = collect_dataset("shapes", root / "train", episodes=300, steps=30, seed=0, image_size=20,
                            progress=False, env_kwargs=two)  # fmt: skip
    held_out = collect_dataset("shapes", root / "eval", episodes=100, steps=10, seed=1, image_size=20,
                               progress=False, env_kwargs=two)  # fmt: skip
    return (load_dataset(train, horizon=1, batch_size=64, env="shapes"),
            load_dataset(held_out, horizon=1, batch_size=64, env="shapes"))  # fmt: skip


def train_small_compas(
    train: COMPASDataset,
    steps: int,
    *,
    seed: int = 0,
    warm: int = WARM,
    lr: float = 5e-4,
    slots: dict[str, Any] | None = None,
    bf16: bool = False,
) -> COMPASWorldModel:
    """The CPU main job's recipe in miniature: ``warm`` dVAE warm-start steps with the codebook
    term fading out, then ``steps`` of the whole model with a linear warmup and a cosine decay;
    returned in eval mode. ``slots``: fields of :class:`~torchrl_compas.config.SlotEncoderConfig`
    over :data:`SLOTS`; ``bf16``: autocast (emulated, and about 13x slower, on a CPU without
    AVX512-BF16 or AMX)."""
    torch.manual_seed(seed)
    cfg = COMPASConfig.small()
    cfg.slots = dataclasses.replace(cfg.slots, **{**SLOTS, **(slots or {})})
    cfg.transformer = TransformerConfig(layers=2, heads=4, width=128)
    wm = make_compas_world_model(cfg, action_spec_of(train))
    loss_fn = COMPASLoss(wm, codebook_coef=0.01)
    schedule = SimpleNamespace(dvae_lr=1e-3, lr=lr, warmup_steps=100, lr_schedule="cosine", dvae_warmup_steps=warm)
    opt, scheduler = make_optimizer(wm, schedule, total_steps=warm + steps)
    for step in range(warm + steps):
        wm.tokenizer.set_tau(cosine_tau(step, 1.0, 0.1, warm))
        loss_fn.codebook_coef = 0.01 * linear_fade(step, 300)
        batch = train.sample_transitions().reshape(-1)
        autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)
        train_step(loss_fn, batch, opt, scheduler, dvae_only=step < warm, grad_clip=1.0, autocast=autocast)
    return wm.eval()
