"""Image output through Pillow (PNG, looping GIF) and the frame layouts the reports draw."""

from __future__ import annotations

from pathlib import Path

import torch
from PIL import Image


def frame_strip(frames: torch.Tensor, gap: int = 2, scale: int = 1) -> torch.Tensor:
    """Lay frames side by side.

    Args:
        frames: ``uint8 [T, 3, H, W]`` (or float in ``[0, 1]``).
        gap: white pixels between frames.
        scale: integer upscaling (nearest) for small frames.

    Returns:
        ``uint8 [H * scale, T * (W * scale + gap) - gap, 3]``, ready for :func:`save_png`.
    """
    if frames.is_floating_point():
        frames = (frames.clamp(0, 1) * 255).round().to(torch.uint8)
    if frames.ndim != 4 or frames.shape[1] != 3:
        raise ValueError(f"frames must be [T, 3, H, W]; got {list(frames.shape)}.")
    frames = frames.repeat_interleave(scale, -1).repeat_interleave(scale, -2)
    t, _, h, w = frames.shape
    out = torch.full((h, t * (w + gap) - gap, 3), 255, dtype=torch.uint8)
    for i in range(t):
        out[:, i * (w + gap) : i * (w + gap) + w] = frames[i].permute(1, 2, 0)
    return out


def save_png(path: str | Path, image: torch.Tensor) -> Path:
    """Write ``uint8 [H, W, 3]`` as an 8-bit RGB PNG (Pillow)."""
    if image.dtype != torch.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"image must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}.")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image.contiguous().numpy(), mode="RGB").save(path, format="PNG", optimize=True)
    return path


def slot_masks_image(frames: torch.Tensor, attention: torch.Tensor, scale: int = 2) -> torch.Tensor:
    """Slot attention maps over frames, as the paper's Figure 3: one row per frame, the frame then
    each slot's mask applied to it.

    Args:
        frames: ``uint8 [T, 3, H, W]``.
        attention: ``[T, K, N]`` slot attention over the ``N = (H/4) * (W/4)`` tokens.

    Returns:
        ``uint8 [T * H', (K + 1) * W', 3]``.
    """
    t, _, h, w = frames.shape
    k, n = attention.shape[1:]
    g = int(round(n**0.5))
    masks = attention.float().reshape(t, k, 1, g, g)
    masks = torch.nn.functional.interpolate(masks.flatten(0, 1), size=(h, w), mode="nearest").view(t, k, 1, h, w)
    base = frames.float()[:, None]  # [T, 1, 3, H, W]
    shaded = (base * (0.15 + 0.85 * masks)).round().clamp(0, 255).to(torch.uint8)  # [T, K, 3, H, W]
    rows = [frame_strip(torch.cat([frames[i : i + 1], shaded[i]]), scale=scale) for i in range(t)]
    gap = torch.full((2, rows[0].shape[1], 3), 255, dtype=torch.uint8)
    return torch.cat([r for row in rows for r in (row, gap)][:-1])


def rollout_image(real: torch.Tensor, predicted: torch.Tensor, scale: int = 2) -> torch.Tensor:
    """Real frames above predicted ones: ``[T, 3, H, W]`` each -> ``uint8`` image."""
    top, bottom = frame_strip(real, scale=scale), frame_strip(predicted, scale=scale)
    gap = torch.full((4, top.shape[1], 3), 255, dtype=torch.uint8)
    return torch.cat([top, gap, bottom])


def save_gif(path: str | Path, frames: torch.Tensor, fps: int = 4, scale: int = 2) -> Path:
    """Write frames ``[T, 3, H, W]`` (``uint8``, or float in ``[0, 1]``) as a looping GIF (Pillow,
    an adaptive palette per frame: exact for frames of at most 256 colours)."""
    if frames.is_floating_point():
        frames = (frames.clamp(0, 1) * 255).round().to(torch.uint8)
    if frames.ndim != 4 or frames.shape[1] != 3 or frames.shape[0] == 0:
        raise ValueError(f"frames must be a non-empty [T, 3, H, W]; got {list(frames.shape)}.")
    frames = frames.repeat_interleave(scale, -1).repeat_interleave(scale, -2)
    images = [Image.fromarray(f.permute(1, 2, 0).contiguous().numpy(), mode="RGB") for f in frames]
    paletted = [im.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for im in images]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    paletted[0].save(path, format="GIF", save_all=True, append_images=paletted[1:], loop=0,
                     duration=max(10, round(1000 / fps)), disposal=1, optimize=False)  # fmt: skip
    return path
