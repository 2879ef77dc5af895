"""Minimal image output (PNG via zlib, no imaging library) and frame strips."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import torch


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
    """Write ``uint8 [H, W, 3]`` as an 8-bit RGB PNG."""
    if image.dtype != torch.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"image must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}.")
    h, w, _ = image.shape
    raw = b"".join(b"\x00" + bytes(row) for row in image.contiguous().numpy().reshape(h, w * 3))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    return path
