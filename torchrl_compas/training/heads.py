"""The planning heads on a trained representation: encode a split's transitions once, measure how
well the reward head and the slot-space head fit them, and fit the heads further.

Both heads learn on detached slots (:class:`~torchrl_compas.objectives.COMPASLoss`), so fitting
them on a frozen, trained representation is the same objective run for longer: the targets are
the slots of frame t+1 encoded from slot attention started at the slots of frame t (slot k stays
object k) and the reward ``("next", "reward")``.

A planner scores rollouts of several steps, which one-step fitting leaves unfitted:
:func:`encode_episodes` encodes whole episodes, :func:`fit_heads_rollout` fits the slot-space
head's H-step rollouts and the reward read on them, and :func:`rollout_errors` measures them,
the reward's change over the rollout included (what ranks a planner's candidates).

Dimensions: T transitions (or steps of an episode), E episodes, K slots, D slot width, A action size.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_compas.data.dataset import COMPASDataset, to_transitions
from torchrl_compas.training.loop import optimizer_step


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
    head = _reward_head(world_model)
    sd = world_model.slot_dynamics
    n = transitions.shape[0]

    def batch_loss(gen: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        b = transitions[torch.randint(0, n, (batch_size,), generator=gen)]
        loss_r = F.mse_loss(head(b["next_slots"]), b["reward"])
        loss, losses = loss_r, {"reward": float(loss_r.detach())}
        if sd is not None:
            loss_d = F.mse_loss(sd.step(b["slots"], b["action"]), b["next_slots"])
            loss = loss + loss_d
            losses["slot_dynamics"] = float(loss_d.detach())
        return loss, losses

    return _fit(world_model, batch_loss, steps=steps, lr=lr, seed=seed, progress=progress, desc="fit heads")


def _fit(world_model, batch_loss, *, steps: int, lr: float, seed: int, progress: bool, desc: str) -> dict[str, float]:
    """``steps`` Adam steps (cosine-annealed ``lr``) on the reward head and the slot-space head
    (when there is one) of ``batch_loss(generator) -> (loss, losses)``; returns the last losses."""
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
    bar = None
    if progress:
        bar = tqdm(total=steps, desc=desc, unit="step", dynamic_ncols=True, mininterval=1.0)
    losses: dict[str, float] = {}
    with torch.enable_grad():
        for step in range(steps):
            loss, losses = batch_loss(gen)
            if not torch.isfinite(loss):  # as training stops: never a step (or a saved head) from it
                raise FloatingPointError(
                    f"the heads' loss is {loss.item()} at fitting step {step}: lower the learning rate (lr={lr}) or "
                    "check the data's rewards; nothing was saved."
                )
            optimizer_step(loss, opt, sched)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    world_model.eval()
    return losses


# ------------------------------------------------------------------------ multi-step (rollout) fit
@torch.no_grad()
def encode_episodes(
    world_model, dataset: COMPASDataset, *, episodes_per_batch: int = 50, seed: int = 0, progress: bool = False
) -> TensorDict:
    """Every episode of ``dataset`` through the frozen encoder, each frame's slot attention started
    at the previous frame's slots (slot k follows one object through the episode): a tensordict
    ``[E]`` with ``slots [E, T, K, D]``, ``action [E, T-1, A]`` and ``reward [E, T-1, 1]``
    (``reward[:, t]`` follows ``action[:, t]``, observed in ``slots[:, t + 1]``)."""
    was_training = world_model.training
    world_model.eval()
    encoder = world_model.slot_encoder
    eps = dataset.episodes()
    if eps.shape[1] < 2:
        raise ValueError(f"encode_episodes needs episodes of >= 2 steps; the dataset's have {eps.shape[1]}.")
    gen = torch.Generator().manual_seed(seed)
    out = []
    bar = None
    if progress:
        bar = tqdm(total=eps.shape[0], desc="encode episodes", unit="ep", dynamic_ncols=True)
    try:
        for a in range(0, eps.shape[0], episodes_per_batch):
            ep = eps[a : a + episodes_per_batch]
            pixels = ep.get("pixels")
            e, t = pixels.shape[:2]
            tokens = world_model.tokenizer.encode(pixels.reshape(e * t, *pixels.shape[2:])).reshape(e, t, -1)
            slots = [encoder.encode(tokens[:, 0], generator=gen)[0]]
            for i in range(1, t):
                slots.append(encoder.encode(tokens[:, i], slots=slots[-1])[0])
            fields = {"slots": torch.stack(slots, 1), "action": ep.get("action")[:, :-1].float(),
                      "reward": ep.get(("next", "reward"))[:, :-1].float()}  # fmt: skip
            out.append(TensorDict(fields, batch_size=[e]))
            if bar is not None:
                bar.update(e)
    finally:
        world_model.train(was_training)
        if bar is not None:
            bar.close()
    return torch.cat(out)


def episode_transitions(episodes: TensorDict) -> TensorDict:
    """Episodes from :func:`encode_episodes` as one-step transitions ``[E * (T-1)]`` with
    ``slots``, ``next_slots``, ``action`` and ``reward`` (what :func:`fit_heads` and
    :func:`head_errors` take)."""
    s = episodes["slots"]
    fields = {"slots": s[:, :-1], "next_slots": s[:, 1:], "action": episodes["action"], "reward": episodes["reward"]}
    return TensorDict(fields, batch_size=[s.shape[0], s.shape[1] - 1]).reshape(-1)


def _windows(episodes: TensorDict, n: int, horizon: int, generator: torch.Generator) -> tuple[torch.Tensor, ...]:
    """``n`` random windows: ``slots [n, H+1, K, D]``, ``action [n, H, A]``, ``reward [n, H, 1]``."""
    e = torch.randint(0, episodes.shape[0], (n, 1), generator=generator)
    t = torch.randint(0, episodes["action"].shape[1] - horizon + 1, (n, 1), generator=generator)
    steps = t + torch.arange(horizon + 1)
    return episodes["slots"][e, steps], episodes["action"][e, steps[:, :-1]], episodes["reward"][e, steps[:, :-1]]


def _imagine(world_model, slots: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """The slot-space head rolled out from ``slots [n, K, D]`` over ``actions [n, H, A]``:
    ``[n, H, K, D]``."""
    sd = world_model.slot_dynamics
    out = []
    for k in range(actions.shape[1]):
        slots = sd.step(slots, actions[:, k])
        out.append(slots)
    return torch.stack(out, 1)


def _check_horizon(episodes: TensorDict, horizon: int) -> None:
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an int >= 1; got {horizon!r}.")
    if horizon > episodes["action"].shape[1]:
        raise ValueError(
            f"horizon {horizon} is longer than the episodes' {episodes['action'].shape[1]} transitions; "
            "use a shorter horizon."
        )


def _r2(prediction: torch.Tensor, target: torch.Tensor) -> float:
    var = float(target.var())
    return 1.0 - float(F.mse_loss(prediction, target)) / var if var > 0 else float("nan")


@torch.no_grad()
def rollout_errors(
    world_model, episodes: TensorDict, horizons=(1, 3, 5), *, windows: int = 4096, seed: int = 1
) -> dict[str, dict[str, float]]:
    """How the slot-space head's imagined slots and the reward head read on them hold up over
    several steps, on ``windows`` random windows of ``episodes`` (from :func:`encode_episodes`;
    each window starts at a frame with a known reward, its episode's second frame or later).
    Per horizon ``h``:

    - ``slots_mse``: imagined slots h steps ahead against the encoded frame's, beside ``copy_mse``
      (the start slots as the prediction) and their ratio ``slots_vs_copy``.
    - ``reward_r2``: the reward head on the imagined slots against the reward of step h;
      ``reward_r2_encoded`` is the same head on the encoded frame (what a perfect head would give).
    - ``reward_change_r2`` (and ``_encoded``): the same for the change of the reward over the h
      steps, the head's reading at the start subtracted. A planner compares sequences from one
      start, so this is the part that ranks them; the reward itself is mostly the start state's.
    """
    if world_model.slot_dynamics is None:
        raise ValueError("rollout_errors needs the slot-space head (COMPASConfig.dynamics.kind='slots').")
    head = _reward_head(world_model)
    out = {}
    for h in horizons:
        _check_horizon(episodes, h)
        if h + 1 > episodes["action"].shape[1]:
            raise ValueError(
                f"horizon {h} needs episodes of > {h + 1} transitions (a window starts after a known reward); "
                f"these have {episodes['action'].shape[1]}."
            )
        slots, actions, reward = _windows(episodes, windows, h + 1, torch.Generator().manual_seed(seed))
        start, before = slots[:, 1], reward[:, 0]  # the window proper starts after its first transition
        imagined = _imagine(world_model, start, actions[:, 1:])[:, -1]
        target, r = slots[:, -1], reward[:, -1]
        mse, copy = float(F.mse_loss(imagined, target)), float(F.mse_loss(start, target))
        at_start, on_imagined, on_target = head(start), head(imagined), head(target)
        out[str(h)] = {"slots_mse": mse, "copy_mse": copy, "slots_vs_copy": mse / copy if copy > 0 else float("nan"),
                       "reward_r2": _r2(on_imagined, r), "reward_r2_encoded": _r2(on_target, r),
                       "reward_change_r2": _r2(on_imagined - at_start, r - before),
                       "reward_change_r2_encoded": _r2(on_target - at_start, r - before)}  # fmt: skip
    return out


def fit_heads_rollout(
    world_model,
    episodes: TensorDict,
    *,
    horizon: int,
    steps: int,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Fit the reward head and the slot-space head on ``horizon``-step windows of ``episodes``
    (from :func:`encode_episodes`), as a planner uses them: the slot-space head is rolled out
    from the window's first slots over its actions, and at each imagined step

    - the imagined slots are pulled to the encoded frame's (slot MSE, over the copy MSE of one step),
    - the reward head read on the imagined slots is pulled to the real reward (squared error over
      the reward's variance); its gradient reaches the slot-space head too, so the rollout keeps
      what the reward depends on,

    and the reward head is also fitted on the encoded frames. ``horizon=1`` is one-step fitting
    (:func:`fit_heads`) with the two losses scaled alike. Adam with a cosine-annealed ``lr``;
    every other parameter stays as it is. Returns the last losses."""
    if world_model.slot_dynamics is None:
        raise ValueError("fit_heads_rollout needs the slot-space head (COMPASConfig.dynamics.kind='slots').")
    _check_horizon(episodes, horizon)
    head = _reward_head(world_model)
    s = episodes["slots"]
    slot_scale = float(F.mse_loss(s[:, :-1], s[:, 1:])) or 1.0
    reward_scale = float(episodes["reward"].var()) or 1.0

    def batch_loss(gen: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        slots, actions, reward = _windows(episodes, batch_size, horizon, gen)
        imagined = _imagine(world_model, slots[:, 0], actions)  # [B, H, K, D]
        loss_slots = F.mse_loss(imagined, slots[:, 1:])
        loss_imagined = F.mse_loss(head(imagined.flatten(0, 1)), reward.flatten(0, 1))
        loss_encoded = F.mse_loss(head(slots[:, 1:].flatten(0, 1)), reward.flatten(0, 1))
        loss = loss_slots / slot_scale + (loss_imagined + loss_encoded) / reward_scale
        return loss, {"slots": float(loss_slots.detach()), "reward_imagined": float(loss_imagined.detach()),
                      "reward_encoded": float(loss_encoded.detach())}  # fmt: skip

    return _fit(world_model, batch_loss, steps=steps, lr=lr, seed=seed, progress=progress,
                desc=f"fit heads ({horizon}-step rollouts)")  # fmt: skip
