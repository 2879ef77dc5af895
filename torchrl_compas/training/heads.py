"""The planning heads on a trained representation: encode a split's transitions once, measure how
well the reward head and the slot-space head fit them, and fit the heads further.

Both heads learn on detached slots (:class:`~torchrl_compas.objectives.COMPASLoss`), so fitting
them on a frozen, trained representation is the same objective run for longer: the targets are
the slots of frame t+1 encoded from slot attention started at the slots of frame t (slot k stays
object k) and the reward ``("next", "reward")``.

Dimensions: T transitions, K slots, D slot width, A action size.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDict

from torchrl_compas.data.dataset import COMPASDataset, to_transitions


@torch.no_grad()
def encode_transitions(
    world_model, dataset: COMPASDataset, *, episodes_per_batch: int = 20, seed: int = 0, progress: bool = False
) -> TensorDict:
    """Every transition of ``dataset`` through the frozen encoder: a tensordict ``[T]`` with
    ``slots``, ``next_slots`` (``[T, K, D]``), ``action [T, A]`` and ``reward [T, 1]``."""
    was_training = world_model.training
    world_model.eval()
    encoder = world_model.slot_encoder
    eps = dataset.episodes()
    gen = torch.Generator().manual_seed(seed)
    out = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=eps.shape[0], desc="encode transitions", unit="ep", dynamic_ncols=True)
    try:
        for a in range(0, eps.shape[0], episodes_per_batch):
            tr = to_transitions(eps[a : a + episodes_per_batch]).reshape(-1)
            tokens = world_model.tokenizer.encode(tr.get("pixels"))
            slots = encoder.encode(tokens, generator=gen)[0]
            next_tokens = world_model.tokenizer.encode(tr.get(("next", "pixels")))
            next_slots = encoder.encode(next_tokens, slots=slots)[0]
            fields = {"slots": slots, "next_slots": next_slots, "action": tr.get("action").float(),
                      "reward": tr.get(("next", "reward")).float()}  # fmt: skip
            out.append(TensorDict(fields, batch_size=[slots.shape[0]]))
            if bar is not None:
                bar.update(min(episodes_per_batch, eps.shape[0] - a))
    finally:
        world_model.train(was_training)
        if bar is not None:
            bar.close()
    return torch.cat(out)


def _reward_head(world_model):
    return world_model.reward_model.module


@torch.no_grad()
def head_errors(world_model, transitions: TensorDict, batch_size: int = 2048) -> dict[str, float]:
    """How well the heads fit ``transitions`` (from :func:`encode_transitions`):

    - ``reward_r2``: 1 - MSE / variance of the reward; ``reward_rmse``.
    - ``dynamics_mse``: the slot-space head's MSE to the next slots, beside ``copy_mse`` (the
      current slots as the prediction) and their ratio ``dynamics_vs_copy`` (< 1: it predicts).
    """
    head = _reward_head(world_model)
    sd = world_model.slot_dynamics
    r_err = d_err = c_err = 0.0
    n = transitions.shape[0]
    for a in range(0, n, batch_size):
        b = transitions[a : a + batch_size]
        r_err += float(F.mse_loss(head(b["next_slots"]), b["reward"], reduction="sum"))
        c_err += float(F.mse_loss(b["slots"], b["next_slots"], reduction="sum"))
        if sd is not None:
            d_err += float(F.mse_loss(sd.step(b["slots"], b["action"]), b["next_slots"], reduction="sum"))
    var = float(transitions["reward"].var())
    numel = transitions["slots"][0].numel()
    out = {"reward_rmse": math.sqrt(r_err / n), "reward_r2": 1.0 - (r_err / n) / var if var > 0 else float("nan"),
           "copy_mse": c_err / (n * numel)}  # fmt: skip
    if sd is not None:
        out["dynamics_mse"] = d_err / (n * numel)
        out["dynamics_vs_copy"] = out["dynamics_mse"] / out["copy_mse"]
    return out


def fit_heads(
    world_model,
    transitions: TensorDict,
    *,
    steps: int,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Fit the reward head and the slot-space head (when there is one) on ``transitions`` for
    ``steps`` Adam steps (cosine-annealed ``lr``); every other parameter stays as it is.
    Returns the last losses."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1; got {steps}.")
    head = _reward_head(world_model)
    sd = world_model.slot_dynamics
    params = list(head.parameters()) + (list(sd.parameters()) if sd is not None else [])
    opt = torch.optim.Adam(params, lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    head.train()
    if sd is not None:
        sd.train()
    n = transitions.shape[0]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=steps, desc="fit heads", unit="step", dynamic_ncols=True, mininterval=1.0)
    losses: dict[str, float] = {}
    with torch.enable_grad():
        for _ in range(steps):
            b = transitions[torch.randint(0, n, (batch_size,), generator=gen)]
            loss_r = F.mse_loss(head(b["next_slots"]), b["reward"])
            loss = loss_r
            losses["reward"] = float(loss_r.detach())
            if sd is not None:
                loss_d = F.mse_loss(sd.step(b["slots"], b["action"]), b["next_slots"])
                loss = loss + loss_d
                losses["slot_dynamics"] = float(loss_d.detach())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    world_model.eval()
    return losses
