"""Pixel preprocessing in torch (TorchRL's ``Resize`` and ``CenterCrop`` need torchvision)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def crop_resize(
    frames: torch.Tensor,
    size: int,
    rows: tuple[int, int | None] = (0, None),
    cols: tuple[int, int | None] = (0, None),
    mode: str = "bicubic",
) -> torch.Tensor:
    """Crop channels-last frames and resize them to ``size x size``, channels first.

    Args:
        frames: ``uint8 [*, H, W, C]`` (as gym renders them).
        size: output side.
        rows, cols: crop ranges ``(start, stop)`` (``stop=None``: to the end).
        mode: ``torch.nn.functional.interpolate`` mode; bicubic and bilinear use antialiasing,
            so that thin objects (Pong's ball) survive the downscale.

    Returns:
        ``uint8 [*, C, size, size]``.
    """
    x = frames[..., rows[0] : rows[1], cols[0] : cols[1], :].movedim(-1, -3)
    lead = x.shape[:-3]
    x = x.reshape(-1, *x.shape[-3:]).float()
    antialias = mode in ("bilinear", "bicubic")
    x = F.interpolate(x, size=(size, size), mode=mode, align_corners=False if antialias else None, antialias=antialias)
    return x.round_().clamp_(0, 255).to(torch.uint8).reshape(*lead, x.shape[1], size, size)
