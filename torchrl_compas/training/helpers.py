"""Pieces of the training recipe: optimiser and schedules, logger, validation, step seeding."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch.optim.lr_scheduler import LambdaLR
from torchrl.data import Bounded, OneHot
from torchrl.record.loggers import get_logger
from torchrl.record.loggers.csv import CSVLogger

from torchrl_compas.baselines import CSWMLoss, make_cswm_world_model
from torchrl_compas.data import COMPASDataset
from torchrl_compas.modules import COMPASWorldModel, make_compas_world_model
from torchrl_compas.objectives import COMPASLoss
from torchrl_compas.protocol import SlotWorldModel
from torchrl_compas.report.evaluation import episode_pictures
from torchrl_compas.report.images import slot_masks_image
from torchrl_compas.training.config import check_logger_backend, cswm_config, is_cswm, model_config, reward_coef
from torchrl_compas.training.schedules import LR_SCHEDULES, linear_warmup


def action_spec_of(dataset: COMPASDataset):
    """The action spec a dataset's actions were drawn from: ``OneHot(A)`` for discrete envs,
    ``Bounded(-1, 1, [A])`` for continuous ones."""
    a = dataset.data["action"]
    size = a.shape[-1]
    discrete = not a.is_floating_point() or dataset.env in ("pong", "shapes")
    return OneHot(size) if discrete else Bounded(-1.0, 1.0, shape=(size,))


def build_model(cfg: Any, action_spec) -> tuple[SlotWorldModel, Any, Any]:
    """``(world_model, loss_fn, model_config)`` of a training config: COMPAS (presets paper,
    tiny) or a C-SWM baseline (cswm, cswm_soft, cswm_hard)."""
    if is_cswm(cfg):
        model_cfg = cswm_config(cfg)
        world_model = make_cswm_world_model(model_cfg, action_spec)
        return world_model, CSWMLoss(world_model), model_cfg
    model_cfg = model_config(cfg)
    world_model = make_compas_world_model(model_cfg, action_spec)
    world_model.tokenizer.gumbel_noise = cfg.optim.gumbel_noise
    o = cfg.optim
    loss_fn = COMPASLoss(
        world_model,
        reconstruction_coef=o.reconstruction_coef,
        current_tokens_coef=o.current_tokens_coef,
        next_tokens_coef=o.next_tokens_coef,
        reward_coef=reward_coef(cfg),
        slot_dynamics_coef=o.slot_dynamics_coef,
        codebook_coef=o.codebook_coef,
        changed_tokens_weight=o.changed_tokens_weight,
        slot_decoder_coef=o.slot_decoder_coef,
        foreground_weight=o.foreground_weight,
        rare_tokens_power=o.rare_tokens_power,
    )
    return world_model, loss_fn, model_cfg


def make_optimizer(
    world_model: SlotWorldModel, optim_cfg: Any, total_steps: int | None = None
) -> tuple[torch.optim.Adam, LambdaLR]:
    """Adam with the paper's two groups: the dVAE at ``dvae_lr`` without warmup, everything
    else at ``lr`` with a linear warmup over ``warmup_steps``. A model without a dVAE (C-SWM)
    gets one group at ``lr`` (C-SWM: 5e-4, no warmup).

    ``optim_cfg.lr_schedule="cosine"`` (needs ``total_steps``) multiplies every group by a cosine
    decay from 1 at the end of the warmup to 0 at ``total_steps``; ``"constant"`` (the paper,
    and the default when the field is absent) keeps the rates. With ``dvae_warmup_steps`` the
    warmup of the second group starts after the dVAE warm start. ``optim_cfg.freeze_dvae`` (with
    a warm start) ends the dVAE's training with its warm start: its rate follows the schedule
    over the warm start alone (a cosine reaches 0 at its end) and is 0 after."""
    warmup = int(optim_cfg.warmup_steps)
    schedule = getattr(optim_cfg, "lr_schedule", "constant")
    if schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}; got {schedule!r}.")
    offset = int(getattr(optim_cfg, "dvae_warmup_steps", 0) or 0)  # the rest starts after a dVAE warm start
    if schedule == "cosine" and not total_steps:
        raise ValueError("lr_schedule='cosine' needs total_steps (the run's length in optimiser steps).")

    def decay(step: int, start: int = 0, end: int | None = None) -> float:
        if schedule != "cosine":
            return 1.0
        end = total_steps if end is None else end
        t = min(max(step - start, 0) / max(end - start, 1), 1.0)
        return 0.5 * (1.0 + math.cos(math.pi * t))

    def rest_factor(step: int) -> float:
        return linear_warmup(step - offset, warmup) * decay(step, offset + warmup)

    frozen = bool(getattr(optim_cfg, "freeze_dvae", False))
    if frozen and offset < 1:
        raise ValueError("optim.freeze_dvae freezes the dVAE after its warm start; set optim.dvae_warmup_steps > 0.")

    def dvae_factor(step: int) -> float:
        if not frozen:
            return decay(step)
        return 0.0 if step >= offset else decay(step, 0, offset)

    if not isinstance(world_model, COMPASWorldModel):
        params = [p for p in world_model.parameters() if p.requires_grad]
        optimizer = torch.optim.Adam([{"params": params, "lr": optim_cfg.lr, "name": "all"}])
        return optimizer, LambdaLR(optimizer, rest_factor)
    dvae = list(world_model.tokenizer.parameters())
    ids = {id(p) for p in dvae}
    rest = [p for p in world_model.parameters() if id(p) not in ids]
    optimizer = torch.optim.Adam(
        [
            {"params": dvae, "lr": optim_cfg.dvae_lr, "name": "dvae"},
            {"params": rest, "lr": optim_cfg.lr, "name": "rest"},
        ]
    )
    scheduler = LambdaLR(optimizer, [dvae_factor, rest_factor])
    return optimizer, scheduler


def native_bf16(device: torch.device | str = "cpu") -> bool:
    """Whether bf16 autocast runs natively on ``device``: always on CUDA; on CPU only with
    AVX512-BF16 or AMX. Elsewhere (e.g. an AVX2-only AMD EPYC) oneDNN emulates bf16, and a training
    step of the learning test's model ran 13x slower than in fp32 (7.4 s against 101 s for 60 steps)."""
    device = torch.device(device)
    if device.type != "cpu":
        return True
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def step_seed(seed: int, step: int, stream: int = 0) -> int:
    """A seed for one (step, stream): batches and noise are a function of the step, so that a
    resumed run draws exactly what an uninterrupted one would."""
    return (seed * 1_000_003 + step * 7_919 + stream * 104_729) % (2**62)


def flat_hparams(config: dict, prefix: str = "") -> dict[str, Any]:
    """A nested config as ``{"optim.lr": 1e-4, ...}`` with plain values (lists and None as text),
    what every TorchRL logger's ``log_hparams`` accepts.

    Examples:
        >>> flat_hparams({"optim": {"lr": 0.001, "max_steps": None}, "horizons": [1, 5]})
        {'optim.lr': 0.001, 'optim.max_steps': 'None', 'horizons': '[1, 5]'}
    """
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_hparams(value, prefix=f"{name}."))
        elif isinstance(value, bool | int | float | str):
            out[name] = value
        else:
            out[name] = str(value)
    return out


def make_logger(backend: str, run_dir: str, project: str):
    """A TorchRL logger writing under ``run_dir`` (None for ``"none"``). The CSV logger stores
    videos as tensors (``logs/videos/TAG_STEP.pt``, ``uint8 [1, T, 3, H, W]``): TorchRL's
    ``get_logger`` would ask for MP4, which needs torchcodec."""
    if backend == "none":
        return None
    check_logger_backend(backend)
    if backend == "csv":
        return CSVLogger(exp_name="logs", log_dir=run_dir, video_format="pt")

    kwargs: dict[str, Any] = {}
    if backend == "wandb":
        kwargs["project"] = project
    return get_logger(backend, logger_name=run_dir, experiment_name="logs", **kwargs)


def validation_media(world_model: SlotWorldModel, dataset: COMPASDataset, steps: int = 10) -> dict[str, torch.Tensor]:
    """What each validation logs with ``logger.log_video`` (``uint8 [1, T, 3, H, W]``, TorchRL's
    video layout; its loggers have no image call, so a still is a one-frame video), from
    :func:`~torchrl_compas.report.evaluation.episode_pictures` in eval mode with a fixed slot init:

    - ``"val/rollout"``: eval episode 0, real frame beside the predicted one, for ``steps`` steps
      (models that predict frames);
    - ``"val/slot_masks"``: the slot-mask picture of four frames of that episode (models with masks).
    """
    was_training = world_model.training
    world_model.eval()
    try:
        with world_model.fixed_slot_init(0):
            pictures = episode_pictures(world_model, dataset, steps)
    finally:
        world_model.train(was_training)
    out: dict[str, torch.Tensor] = {}
    if "side_by_side" in pictures:
        out["val/rollout"] = pictures["side_by_side"][None]
    if "attention" in pictures:
        image = slot_masks_image(
            pictures["frames"], pictures["attention"].cpu(), steps=pictures["frame_steps"].tolist()
        )
        out["val/slot_masks"] = image.permute(2, 0, 1)[None, None]
    return out


@torch.no_grad()
def validate(loss_fn, dataset: COMPASDataset, batches: int, device: torch.device, seed: int) -> dict[str, float]:
    """Mean loss outputs over held-out batches (COMPAS: token accuracy, CE, reconstruction MSE;
    C-SWM: energies), in eval mode (hard dVAE codes, BatchNorm statistics), seeded."""
    model = loss_fn.world_model
    was_training = model.training
    model.eval()
    totals: dict[str, float] = {}
    rng_state = torch.get_rng_state()
    try:
        for b in range(batches):
            torch.manual_seed(step_seed(seed, b, stream=99))
            out = loss_fn(dataset.sample_transitions().reshape(-1).to(device))
            for key, value in out.items():
                totals[key] = totals.get(key, 0.0) + float(value) / batches
    finally:
        torch.set_rng_state(rng_state)
        model.train(was_training)
    return totals
