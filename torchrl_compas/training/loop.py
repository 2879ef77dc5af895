"""One training step, written once: the recipe (``recipes/train.py``), the head fitting
(:mod:`~torchrl_compas.training.heads`), the learning test and the benchmarks all step through
:func:`train_step` (or :func:`optimizer_step`, for a loss they compute themselves).

A step is: the loss terms of a batch (under ``autocast``), a check of the total, ``zero_grad``,
``backward``, a hook for data parallelism (``sync``), a per-group gradient-norm clip, the
optimiser's step and the scheduler's. What the step number decides before it (the Gumbel
temperature, the codebook term's weight, the dVAE warm start) is :func:`schedule_step`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_compas.training.schedules import cosine_tau, linear_fade


def step_losses(loss_fn, batch: TensorDictBase, dvae_only: bool = False) -> tuple[TensorDictBase, torch.Tensor]:
    """``(terms, total)`` of one training step: the loss's output tensordict and the sum of its
    ``loss_*`` terms. ``dvae_only`` (a dVAE warm start) takes the tokenizer's terms alone
    (``COMPASLoss.tokenizer_losses``), so the slots never see unsettled tokens."""
    out = loss_fn.tokenizer_losses(batch) if dvae_only else loss_fn(batch)
    return out, sum(v for k, v in out.items() if k.startswith("loss_"))


def clip_grad_norm_per_group(optimizer: torch.optim.Optimizer, max_norm: float) -> None:
    """Clip the gradient norm of each parameter group on its own: one global norm would let the
    token losses' gradients shrink the dVAE's steps, which the paper trains from L_rec alone."""
    for group in optimizer.param_groups:
        torch.nn.utils.clip_grad_norm_(group["params"], max_norm)


def optimizer_step(
    loss: torch.Tensor,
    optimizer: torch.optim.Optimizer,
    scheduler: Any | None = None,
    *,
    grad_clip: float | None = None,
    sync: Callable[[], None] | None = None,
) -> None:
    """``zero_grad``, ``loss.backward()``, ``sync()`` (e.g. average the gradients over ranks),
    clip each parameter group's gradient norm to ``grad_clip`` (None: no clip), ``optimizer.step()``
    and ``scheduler.step()``."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if sync is not None:
        sync()
    if grad_clip is not None:
        clip_grad_norm_per_group(optimizer, grad_clip)
    optimizer.step()
    if scheduler is not None:
        scheduler.step()


def train_step(
    loss_fn,
    batch: TensorDictBase,
    optimizer: torch.optim.Optimizer,
    scheduler: Any | None = None,
    *,
    dvae_only: bool = False,
    grad_clip: float | None = None,
    autocast: AbstractContextManager | None = None,
    check_loss: Callable[[torch.Tensor], None] | None = None,
    sync: Callable[[], None] | None = None,
) -> tuple[TensorDictBase, torch.Tensor]:
    """One optimiser step of ``loss_fn`` (a ``COMPASLoss`` or ``CSWMLoss``) on ``batch``.

    Args:
        loss_fn: the loss module; its ``loss_*`` terms are summed (:func:`step_losses`).
        batch: transitions ``[B]`` (``pixels``, ``action``, ``("next", "pixels")``, ...).
        optimizer, scheduler: stepped once each (the scheduler may be None).
        dvae_only: a dVAE warm-start step: the tokenizer's terms alone.
        grad_clip: each parameter group's gradient norm is clipped to it (None: no clip).
        autocast: the forward pass runs inside it (e.g. ``torch.autocast("cpu", torch.bfloat16)``).
        check_loss: called with the total loss before the backward pass (it raises to stop, e.g.
            on a non-finite loss).
        sync: called after the backward pass, before the clip (data parallelism).

    Returns:
        ``(terms, total)``: the loss's output tensordict and the summed loss.
    """
    with autocast if autocast is not None else nullcontext():
        out, loss = step_losses(loss_fn, batch, dvae_only=dvae_only)
    if check_loss is not None:
        check_loss(loss)
    optimizer_step(loss, optimizer, scheduler, grad_clip=grad_clip, sync=sync)
    return out, loss


def schedule_step(world_model, loss_fn, step: int, optim: Any) -> bool:
    """Set what step ``step`` of a COMPAS run decides, from the ``optim`` config (``tau_start``,
    ``tau_end``, ``tau_steps``, ``codebook_coef``, ``codebook_steps``, ``dvae_warmup_steps``,
    ``slot_decoder_warmup_steps``): the Gumbel temperature (cosine), the codebook term's weight
    (fading out linearly), and whether the mixture decoder reads detached slots. Returns whether
    the step is in the dVAE warm start (the tokenizer trains alone)."""
    world_model.tokenizer.set_tau(cosine_tau(step, optim.tau_start, optim.tau_end, optim.tau_steps))
    if optim.codebook_coef > 0:
        # the codebook term fades out linearly over its first steps: it separates the objects'
        # codes early, but held on it keeps every code soft and unstable
        loss_fn.codebook_coef = optim.codebook_coef * linear_fade(step, optim.codebook_steps)
    # the mixture decoder first learns to read the slots before it shapes them
    loss_fn.slot_decoder_detached = step < optim.dvae_warmup_steps + optim.slot_decoder_warmup_steps
    return step < optim.dvae_warmup_steps
