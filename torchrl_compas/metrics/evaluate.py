"""The evaluation protocol of docs/design.md ("Evaluation protocol"), implemented once.

For a pool of P eval episodes: a seeded start step s_e per episode; target slots
``encode(x[s_e + k])``; predicted slots ``rollout(encode(x[s_e]), a[s_e .. s_e + k - 1])``
(actions aligned with the start step); Hungarian-matched ``[P, P]`` distances; HITS@1 and MRR of
the true prediction under a tie rule. The copy baseline predicts the start frame's slots.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_compas import keys as K
from torchrl_compas.data import COMPASDataset
from torchrl_compas.metrics.binding import binding_metrics, summarize
from torchrl_compas.metrics.matching import slot_distance_matrix
from torchrl_compas.metrics.pixels import mse, psnr_of_mean_mse
from torchrl_compas.metrics.ranking import Ties, hits_at_k, mean_reciprocal_rank
from torchrl_compas.protocol import SlotWorldModel

Distance = Literal["hungarian", "flat"]
"""How predicted and target slots are compared (:data:`DISTANCES` describes each)."""

DISTANCES = {
    "hungarian": "Hungarian-matched sum over slots of the squared difference averaged over the slot dimension",
    "flat": "objects in their own order: sum over objects of the squared difference averaged over the "
    "embedding dimension (C-SWM's flattened L2, up to a constant factor)",
}
"""What each :data:`Distance` computes (recorded in every report's protocol)."""


def draw_starts(num_episodes: int, steps: int, max_horizon: int, seed: int) -> torch.Tensor:
    """Seeded start steps ``int64 [P]`` in ``[0, steps - 1 - max_horizon]``."""
    if max_horizon >= steps:
        raise ValueError(f"horizon {max_horizon} does not fit in episodes of {steps} steps.")
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, steps - max_horizon, (num_episodes,), generator=g)


def data_record(dataset: COMPASDataset) -> dict[str, Any]:
    """What a report was computed on: the split's name relative to its data root, its env,
    episodes, steps and collection seed, and the SHA-256 of each storage file recorded at
    collection (so a cached report is reused only for the same data)."""
    meta = dataset.metadata
    return {"split": dataset.name, "env": meta.get("env"), "episodes": dataset.num_episodes, "steps": dataset.steps,
            "seed": meta.get("seed"), "checksums": meta.get("checksums")}  # fmt: skip


@torch.no_grad()
def evaluate(
    world_model: SlotWorldModel,
    dataset: COMPASDataset,
    *,
    horizons: Sequence[int] = (1, 5, 10),
    pool_size: int | None = None,
    ties: Ties = "pessimistic",
    distance: Distance = "hungarian",
    seed: int = 0,
    batch_size: int = 50,
    device: torch.device | str = "cpu",
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate multi-step slot prediction on a dataset's episodes.

    Args:
        world_model: any :class:`~torchrl_compas.protocol.SlotWorldModel` (COMPAS, C-SWM).
        dataset: the eval split (:func:`~torchrl_compas.data.load_dataset`).
        horizons: prediction horizons k.
        pool_size: episodes in the ranking pool (default: all; 30 reproduces the public code's).
        ties: ``"pessimistic"`` (default) or ``"optimistic"``.
        distance: ``"hungarian"`` (default: slots matched by the Hungarian algorithm, needed for
            slot attention, whose slot order is arbitrary) or ``"flat"`` (objects compared in
            their own order, C-SWM's flattened L2; for models with a fixed object order).
        seed: start steps and slot initialisations.
        batch_size: episodes per batched rollout.
        device: where the model runs.
        progress: a progress bar over the pool's episodes (the full protocol takes minutes).

    Returns:
        ``{"protocol": {...}, "model": {k: {...}}, "copy": {k: {...}}}`` with ``hits_at_1``,
        ``mrr`` per horizon, ``distance`` (the mean distance of each prediction to its own target:
        how far it drifts from the re-encoded real frame), ``mse`` (mean over the pool) and
        ``psnr`` (of that mean MSE) when the model predicts frames
        (``has_decoder`` and ``predicts_tokens``: COMPAS with token dynamics; not C-SWM or the
        slot-space head), and ``binding`` when the dataset has ``labels`` and the model has
        slot masks (``has_slot_masks``: COMPAS's slot attention, C-SWM's object maps): the argmax
        masks of the start frames, upsampled to pixels, against the label maps
        (:mod:`~torchrl_compas.metrics.binding`: ``fg_ari``, ``mbo``, ``own_slot_share``,
        ``own_slot_by_object``, ``frames``); ``fg_ari`` is also at the top level. The same
        model, data and seed give the same numbers.
    """
    if distance not in DISTANCES:
        raise ValueError(f"distance must be one of {tuple(DISTANCES)}; got {distance!r}.")
    horizons = sorted({int(h) for h in horizons})
    if not horizons or horizons[0] < 1:
        raise ValueError(f"horizons must be positive ints; got {horizons}.")
    p = dataset.num_episodes if pool_size is None else int(pool_size)
    if not 1 <= p <= dataset.num_episodes:
        raise ValueError(f"pool_size must be in [1, {dataset.num_episodes}] (the eval episodes); got {pool_size}.")
    h_max = horizons[-1]
    episodes = dataset.episodes()
    g = torch.Generator().manual_seed(seed)
    chosen = torch.randperm(dataset.num_episodes, generator=g)[:p].sort().values
    starts = draw_starts(p, dataset.steps, h_max, seed)

    keys = world_model.keys
    was_training = world_model.training
    world_model.eval()
    # pixel metrics need predicted tokens and a decoder (not C-SWM, not COMPAS's slot-space
    # head); binding needs slot masks (COMPAS's attention, C-SWM's object maps) and labels
    decodes = world_model.has_decoder and world_model.predicts_tokens
    labels_key = "labels" if "labels" in dataset.data.keys() and world_model.has_slot_masks else None
    binding = []
    start_slots, pred_slots, pred_pixels = [], {h: [] for h in horizons}, {h: [] for h in horizons}
    target_slots, target_pixels, start_pixels = {h: [] for h in horizons}, {h: [] for h in horizons}, []
    # Encoding must be a function of the frame alone: no per-episode slot noise may link the
    # encoding of a start frame to that of its target (that would hand the copy baseline a
    # fingerprint); the default slot encoder draws one fixed initialisation for every frame.
    bar = None
    if progress:
        bar = tqdm(total=p, desc=f"evaluate {p} episodes, horizons {horizons}", unit="ep", dynamic_ncols=True)
    with world_model.fixed_slot_init(seed + 1):
        try:
            for a in range(0, p, batch_size):
                idx = chosen[a : a + batch_size]
                s = starts[a : a + batch_size]
                eps = episodes[idx]  # [b, steps]
                rows = torch.arange(len(idx))
                px0 = eps[K.PIXELS][rows, s].to(device)
                actions = torch.stack([eps[K.ACTION][rows, s + j] for j in range(h_max)], dim=1).float().to(device)
                if labels_key is not None:
                    # one encoding gives both the start slots and the masks scored against the labels
                    td0 = world_model.encode(TensorDict({keys.pixels: px0}, batch_size=[len(idx)]))
                    slots0 = td0.get(keys.slots)
                    binding.append(binding_metrics(td0.get(keys.slot_attention), eps[labels_key][rows, s]))
                else:
                    _, slots0 = world_model.encode_pixels(px0)
                out = world_model.rollout(TensorDict({keys.slots: slots0}, batch_size=[len(idx)]), actions)
                start_slots.append(slots0.cpu())
                start_pixels.append(px0.cpu())
                for h in horizons:
                    pred_slots[h].append(out.get(keys.slots)[:, h - 1].cpu())
                    pxh = eps[K.PIXELS][rows, s + h].to(device)
                    target_slots[h].append(world_model.encode_pixels(pxh)[1].cpu())
                    if decodes:
                        pred_pixels[h].append(world_model.decode(out.get(keys.tokens)[:, h - 1]).cpu())
                        target_pixels[h].append(pxh.cpu())
                if bar is not None:
                    bar.update(len(idx))
        finally:
            world_model.train(was_training)
            if bar is not None:
                bar.close()

    copy_slots, copy_pixels = torch.cat(start_slots), torch.cat(start_pixels)
    result: dict[str, Any] = {
        "protocol": {
            "pool_size": p,
            "ties": ties,
            "horizons": horizons,
            "seed": seed,
            "episodes": chosen.tolist(),
            "start_steps": starts.tolist(),
            "distance_rule": distance,
            "distance": DISTANCES[distance],
        },
        "data": data_record(dataset),
        "model": {},
        "copy": {},
    }
    if binding:
        result["binding"] = {**summarize(binding, dataset.object_names), "frames": p}
        result["fg_ari"] = result["binding"]["fg_ari"]
    for h in horizons:
        target = torch.cat(target_slots[h])
        for name, slots, frames in (
            ("model", torch.cat(pred_slots[h]), torch.cat(pred_pixels[h]) if decodes else None),
            ("copy", copy_slots, copy_pixels),
        ):
            if distance == "hungarian":
                d = slot_distance_matrix(target.float(), slots.float())
            else:
                d = flat_distance_matrix(target.float(), slots.float())
            result[name][h] = {"hits_at_1": hits_at_k(d, 1, ties), "mrr": mean_reciprocal_rank(d, ties),
                               "distance": float(d.diagonal().mean())}  # fmt: skip
            if decodes:
                real = torch.cat(target_pixels[h])
                result[name][h].update(mse=float(mse(frames, real).mean()), psnr=psnr_of_mean_mse(frames, real))
    return result


def flat_distance_matrix(targets: torch.Tensor, predictions: torch.Tensor) -> torch.Tensor:
    """``[P, P]`` distances between ``targets [P, K, D]`` and ``predictions [P, K, D]`` with the
    objects compared in their own order (no matching): ``sum_k mean_d (t_k - p_k)^2``."""
    t, p = targets.flatten(1), predictions.flatten(1)
    return torch.cdist(t.double(), p.double()).pow(2).to(targets.dtype) / targets.shape[-1]
