"""Binding metrics: how well slot masks segment a frame into its objects.

All of them compare a predicted segmentation (the argmax slot per pixel, :func:`segment`) with
an object label map (``0`` background, one id per object, as the datasets' ``labels``):

- :func:`~torchrl_compas.metrics.pixels.fg_ari`: the adjusted Rand index over foreground pixels;
- :func:`mean_best_overlap` (mBO, as in OCLF and DINOSAUR): for every object, the best IoU of a
  predicted segment with its mask, averaged over objects;
- :func:`own_slots`: whether every object has a slot of its own, shared with no other object and
  not with the background. It is judged on the masks' own grid (:func:`cell_labels`: a cell
  belongs to the object with the most pixels in it, else to the background), since a mask cell
  cannot split an object from the background around it: on 2D Shapes at 20 px a diamond covers
  4 of its token's 16 pixels.

Dimensions: B frames, K slots, N = g * g mask cells, H = W pixels.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from torchrl_compas.metrics.pixels import fg_ari


def segment(masks: torch.Tensor, image_size: int) -> torch.Tensor:
    """The argmax slot of every pixel: ``masks [B, K, N]`` on a square ``g x g`` grid ->
    ``int64 [B, H, W]`` (each cell's slot repeated over the pixels it covers, nearest-neighbour).

    Examples:
        >>> masks = torch.tensor([[[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 1.0, 0.0]]])  # [1, K=2, N=4]
        >>> segment(masks, 4)[0].tolist()
        [[0, 0, 1, 1], [0, 0, 1, 1], [1, 1, 0, 0], [1, 1, 0, 0]]
    """
    b, _, n = masks.shape
    g = int(round(n**0.5))
    if g * g != n:
        raise ValueError(f"masks must lie on a square grid (N = g * g); got N={n}.")
    cells = masks.argmax(1).view(b, 1, g, g).float()
    return F.interpolate(cells, size=(image_size, image_size), mode="nearest").view(b, image_size, image_size).long()


def _overlaps(labels: torch.Tensor, segments: torch.Tensor, background: int = 0) -> torch.Tensor:
    """``[B, L, S]`` pixel counts of every (label, segment) pair (``L`` covers ``background``)."""
    b = labels.shape[0]
    t = F.one_hot(labels.reshape(b, -1).long(), max(int(labels.max()), background) + 1).float()  # [B, P, L]
    s = F.one_hot(segments.reshape(b, -1).long(), int(segments.max()) + 1).float()  # [B, P, S]
    return t.transpose(1, 2) @ s


def cell_labels(labels: torch.Tensor, grid: int, background: int = 0) -> torch.Tensor:
    """Label maps ``[B, H, W]`` on a ``grid x grid`` mask grid ``int64 [B, grid, grid]``: each cell
    takes the object (a label but ``background``) with the most pixels in it, the background
    only where the cell holds no object pixel.

    Examples:
        >>> labels = torch.zeros(1, 4, 4, dtype=torch.long)
        >>> labels[0, 0, 0], labels[0, 3, 2:] = 1, 2  # one pixel of object 1, two of object 2
        >>> cell_labels(labels, 2)[0].tolist()
        [[1, 0], [0, 2]]
    """
    n_labels = max(int(labels.max()), background) + 1
    one_hot = F.one_hot(labels.long(), n_labels).movedim(-1, 1).float()  # [B, L, H, W]
    counts = F.adaptive_avg_pool2d(one_hot, grid)  # [B, L, g, g], shares of each cell
    objects = counts.clone()
    objects[:, background] = 0
    share, best = objects.max(1)
    return torch.where(share > 0, best, torch.full_like(best, background))


def mean_best_overlap(labels: torch.Tensor, segments: torch.Tensor, background: int = 0) -> torch.Tensor:
    """Mean best overlap ``[B]``: for each object in the frame (every label but ``background``),
    the largest IoU between its mask and one predicted segment, averaged over the frame's objects.
    1 for a perfect segmentation (up to renaming); NaN for a frame without objects.

    Args:
        labels: ``int [B, H, W]`` ground-truth object ids.
        segments: ``int [B, H, W]`` predicted segment ids (e.g. :func:`segment`).
        background: the label left out.

    Examples:
        >>> labels = torch.tensor([[[0, 1], [2, 2]]])
        >>> float(mean_best_overlap(labels, labels + 5)), float(mean_best_overlap(labels, torch.zeros_like(labels)))
        (1.0, 0.375)
    """
    if labels.shape != segments.shape:
        raise ValueError(f"label maps must have the same shape; got {list(labels.shape)} and {list(segments.shape)}.")
    inter = _overlaps(labels, segments, background)  # [B, L, S]
    area_t, area_s = inter.sum(2, keepdim=True), inter.sum(1, keepdim=True)
    iou = inter / (area_t + area_s - inter).clamp_min(1e-12)
    best = iou.max(2).values  # [B, L]
    present = area_t.squeeze(2) > 0
    present[:, background] = False
    count = present.sum(1)
    out = (best * present).sum(1) / count.clamp_min(1)
    return out.where(count > 0, torch.full_like(out, float("nan")))


def own_slots(labels: torch.Tensor, segments: torch.Tensor, background: int = 0) -> torch.Tensor:
    """``bool [B, L]``: object ``l`` (a label, not ``background``) has a slot of its own in frame
    b. Each label's slot is the segment that covers most of its pixels; an object owns its slot
    when no other label present in the frame (the background included) has the same slot, and
    the slot holds more of the object's pixels than of the background's. False for labels absent
    from the frame (:func:`binding_metrics` gives shares over the frames where an object is
    visible).

    Examples:
        >>> labels = torch.tensor([[[0, 0, 1, 2]]])
        >>> own_slots(labels, torch.tensor([[[0, 0, 1, 2]]])).tolist()  # one slot per object
        [[False, True, True]]
        >>> own_slots(labels, torch.tensor([[[0, 0, 1, 1]]])).tolist()  # 1 and 2 share a slot
        [[False, False, False]]
        >>> own_slots(labels, torch.tensor([[[0, 1, 1, 2]]])).tolist()  # 1 shares with background
        [[False, False, True]]
    """
    if labels.shape != segments.shape:
        raise ValueError(f"label maps must have the same shape; got {list(labels.shape)} and {list(segments.shape)}.")
    inter = _overlaps(labels, segments, background)  # [B, L, S]
    present = inter.sum(2) > 0  # [B, L]
    main = inter.argmax(2)  # [B, L]: the segment that covers most of each label
    same = (main.unsqueeze(2) == main.unsqueeze(1)) & present.unsqueeze(1) & present.unsqueeze(2)  # [B, L, L]
    alone = same.sum(2) == 1  # only the label itself has that segment
    mine = inter.gather(2, main.unsqueeze(2)).squeeze(2)  # [B, L]
    background_there = inter[:, background].gather(1, main)  # background pixels in each label's segment
    owned = present & alone & (mine > background_there)
    owned[:, background] = False
    return owned


def binding_metrics(masks: torch.Tensor, labels: torch.Tensor, background: int = 0) -> dict[str, torch.Tensor]:
    """Per-frame binding of slot masks ``[B, K, N]`` against label maps ``[B, H, W]``.

    Returns:
        ``fg_ari [B]`` and ``mbo [B]`` of the masks upsampled to pixels (NaN for frames without
        objects), ``all_own [B]`` (every visible object has a slot of its own on the mask grid;
        NaN without objects), ``own [B, L]`` and ``visible [B, L]`` (per label, for per-object
        shares).
    """
    masks = masks.float().cpu()
    seg = segment(masks, labels.shape[-1])
    labels = labels.cpu().long()
    g = int(round(masks.shape[-1] ** 0.5))
    own = own_slots(cell_labels(labels, g, background), masks.argmax(1).view(-1, g, g), background)
    if own.shape[1] < int(labels.max()) + 1:  # an object too small to take a cell counts as not owned
        own = F.pad(own, (0, int(labels.max()) + 1 - own.shape[1]))
    b, n_labels = own.shape
    visible = F.one_hot(labels.reshape(b, -1), n_labels).sum(1) > 0  # own_slots' L covers every label
    visible[:, background] = False
    any_object = visible.any(1)
    all_own = ((own | ~visible).all(1)).float()
    return {
        "fg_ari": fg_ari(labels, seg, background),
        "mbo": mean_best_overlap(labels, seg, background),
        "all_own": all_own.where(any_object, torch.full_like(all_own, float("nan"))),
        "own": own,
        "visible": visible,
    }


def summarize(per_frame: list[dict[str, torch.Tensor]], names: dict[int, str] | None = None) -> dict[str, Any]:
    """Means over frames of :func:`binding_metrics` outputs (batches concatenated): ``fg_ari``,
    ``mbo``, ``own_slot_share`` (frames where every visible object has its own slot) and
    ``own_slot_by_object`` (per object: the share of the frames where it is visible in which it
    has its own slot; keys from ``names``, else the label ids)."""
    if not per_frame:
        return {}
    cat = {k: torch.cat([p[k] for p in per_frame]) for k in ("fg_ari", "mbo", "all_own")}
    n_labels = max(p["own"].shape[1] for p in per_frame)

    def pad(x: torch.Tensor) -> torch.Tensor:
        return F.pad(x, (0, n_labels - x.shape[1]))

    own = torch.cat([pad(p["own"]) for p in per_frame])
    visible = torch.cat([pad(p["visible"]) for p in per_frame])
    by_object = {}
    for label in range(n_labels):
        seen = visible[:, label]
        if bool(seen.any()):
            key = (names or {}).get(label, str(label))
            by_object[key] = float(own[seen, label].float().mean())
    return {
        "fg_ari": float(cat["fg_ari"].nanmean()),
        "mbo": float(cat["mbo"].nanmean()),
        "own_slot_share": float(cat["all_own"].nanmean()),
        "own_slot_by_object": by_object,
    }
