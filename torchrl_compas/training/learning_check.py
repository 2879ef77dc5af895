"""The learning check: a small COMPAS trained for a few minutes on 2D Shapes with two objects, the
CPU main job's recipe in miniature. ``tests/test_learning.py`` asserts it beats the copy baseline
(and binds its objects); ``experiments/seeds/learning_seeds.py`` runs it at other seeds and slot
settings.

    train, held_out = two_object_splits(Path("/tmp/learning"))   # collected once, about a minute
    world_model = train_small_compas(train, STEPS, seed=0)        # 6-8 minutes at one thread
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import torch

from torchrl_compas.config import COMPASConfig, TransformerConfig
from torchrl_compas.data import COMPASDataset, collect_dataset, load_dataset
from torchrl_compas.io.checkpoint import rng_state, set_rng_state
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

CHECKS = (450, 550, 650, 750)
"""The whole-model steps (after the warm start) at which an ``until`` callback looks at the model
before the last step: a run that already meets every criterion stops there. Seeds 0-4 first meet
them at 450, 550, 450, 450 and 450, and at every later look
(``results/learning-test/seeds-farthest-k4-850-looks.jsonl``)."""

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


def criteria(result: dict[str, Any], diag: dict[str, Any]) -> dict[str, bool]:
    """What the check asserts of a model, by name, from ``evaluate(wm, held_out, horizons=[1, 3],
    seed=0)`` and ``diagnose(wm, held_out)``: it beats copying at 3 steps by 0.1 HITS@1 and at 1
    step at all, its decoder reads the slots, the dVAE keeps the background and both objects apart,
    the slot masks are not uniform and each object has a slot of its own."""
    model, copy, binding = result["model"], result["copy"], result.get("binding", {})
    return {
        "beats_copy_at_3": model[3]["hits_at_1"] >= copy[3]["hits_at_1"] + 0.1,
        "beats_copy_at_1": model[1]["hits_at_1"] > copy[1]["hits_at_1"],
        "decoder_reads_slots": diag["slot_gap_next"] > 0.5,
        "objects_have_tokens": diag["tokens_distinct"] >= 3,
        "masks_not_uniform": diag["mask_entropy"] < 0.9,
        "one_slot_per_object": binding.get("fg_ari", 0.0) > 0.9 and binding.get("own_slot_share", 0.0) > 0.9,
    }


def train_small_compas(
    train: COMPASDataset,
    steps: int,
    *,
    seed: int = 0,
    warm: int = WARM,
    lr: float = 5e-4,
    slots: dict[str, Any] | None = None,
    bf16: bool = False,
    until: Callable[[COMPASWorldModel, int], bool] | None = None,
    checks: Sequence[int] = CHECKS,
) -> COMPASWorldModel:
    """The CPU main job's recipe in miniature: ``warm`` dVAE warm-start steps with the codebook
    term fading out, then ``steps`` of the whole model with a linear warmup and a cosine decay;
    returned in eval mode. ``slots``: fields of :class:`~torchrl_compas.config.SlotEncoderConfig`
    over :data:`SLOTS`; ``bf16``: autocast (emulated, and about 13x slower, on a CPU without
    AVX512-BF16 or AMX).

    ``until(world_model, step)`` is called after the whole-model steps in ``checks`` below
    ``steps`` and after the last one, with the model in eval mode; training stops at the first
    ``True``. The schedule stays the ``steps``-step one, and every random state (torch's, numpy's,
    Python's) and the model's mode are restored after each call, so a run that is looked at takes
    the same steps as one that is not, up to where it stops."""
    torch.manual_seed(seed)
    cfg = COMPASConfig.small()
    cfg.slots = dataclasses.replace(cfg.slots, **{**SLOTS, **(slots or {})})
    cfg.transformer = TransformerConfig(layers=2, heads=4, width=128)
    wm = make_compas_world_model(cfg, action_spec_of(train))
    loss_fn = COMPASLoss(wm, codebook_coef=0.01)
    schedule = SimpleNamespace(dvae_lr=1e-3, lr=lr, warmup_steps=100, lr_schedule="cosine", dvae_warmup_steps=warm)
    opt, scheduler = make_optimizer(wm, schedule, total_steps=warm + steps)
    looks = {warm + c for c in checks if 0 < c < steps} | {warm + steps}
    for step in range(warm + steps):
        wm.tokenizer.set_tau(cosine_tau(step, 1.0, 0.1, warm))
        loss_fn.codebook_coef = 0.01 * linear_fade(step, 300)
        batch = train.sample_transitions().reshape(-1)
        autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)
        train_step(loss_fn, batch, opt, scheduler, dvae_only=step < warm, grad_clip=1.0, autocast=autocast)
        if until is not None and step + 1 in looks and _look(until, wm, step + 1 - warm):
            break
    return wm.eval()


def _look(until: Callable[[COMPASWorldModel, int], bool], wm: COMPASWorldModel, step: int) -> bool:
    """``until(wm, step)`` in eval mode, with the random states and the mode restored after it."""
    states, was_training = rng_state(), wm.training
    try:
        return bool(until(wm.eval(), step))
    finally:
        set_rng_state(states)
        wm.train(was_training)
