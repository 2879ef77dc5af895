"""Foreground pixels: what differs from a frame's most common colour (the background on every env
here: Pong's field, TriFinger's black surround, 2D Shapes' black). Used by the collapse
diagnostics and by ``COMPASLoss(foreground_weight=...)``.

Dimensions: B frames, H x W pixels.
"""

from __future__ import annotations

import torch

FOREGROUND_THRESHOLD = 0.1
"""A pixel is foreground when some channel differs from the background colour by more than
this (pixel values in ``[0, 1]`` units)."""


def background_colour(pixels: torch.Tensor) -> torch.Tensor:
    """The most common colour of each frame ``uint8 [B, 3, H, W]`` as ``int64 [B, 3, 1, 1]``.

    Examples:
        >>> px = torch.zeros(1, 3, 2, 2, dtype=torch.uint8); px[0, :, 0, 0] = 200
        >>> background_colour(px).flatten().tolist()
        [0, 0, 0]
    """
    px = pixels.to(torch.int64)
    code = (px[:, 0] << 16) | (px[:, 1] << 8) | px[:, 2]  # [B, H, W]
    mode = code.flatten(1).mode(dim=1).values  # [B]
    return torch.stack([(mode >> 16) & 255, (mode >> 8) & 255, mode & 255], dim=1).view(-1, 3, 1, 1)


def foreground_pixels(
    pixels: torch.Tensor, threshold: float = FOREGROUND_THRESHOLD, background: torch.Tensor | None = None
) -> torch.Tensor:
    """``bool [B, H, W]``: pixels of ``uint8 [B, 3, H, W]`` frames that differ from their frame's
    most common colour (or the given ``background [B, 3, 1, 1]``) by more than ``threshold`` (in
    ``[0, 1]`` units) in some channel.

    Examples:
        >>> px = torch.zeros(1, 3, 4, 4, dtype=torch.uint8); px[0, 0, 1, 2] = 200
        >>> foreground_pixels(px)[0].nonzero().tolist()
        [[1, 2]]
    """
    background = background_colour(pixels) if background is None else background
    diff = (pixels.to(torch.int64) - background).abs().amax(dim=1).float() / 255.0
    return diff > threshold
