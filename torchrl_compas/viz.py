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


def _palette() -> torch.Tensor:
    """256 colours: a 6x6x6 colour cube and 40 greys."""
    levels = torch.tensor([0, 51, 102, 153, 204, 255])
    cube = torch.cartesian_prod(levels, levels, levels)
    greys = torch.linspace(0, 255, 42)[1:-1].round().long()[:40, None].expand(-1, 3)
    return torch.cat([cube, greys]).to(torch.uint8)


def save_gif(path: str | Path, frames: torch.Tensor, fps: int = 4, scale: int = 2) -> Path:
    """Write ``uint8 [T, 3, H, W]`` frames as a looping GIF (256-colour palette).

    The LZW stream keeps 9-bit codes by emitting a clear code every 254 literals: simple, valid,
    and small enough for rollout strips.
    """
    if frames.is_floating_point():
        frames = (frames.clamp(0, 1) * 255).round().to(torch.uint8)
    frames = frames.repeat_interleave(scale, -1).repeat_interleave(scale, -2)
    t, _, h, w = frames.shape
    pal = _palette().int()
    pix = frames.permute(0, 2, 3, 1).reshape(t, -1, 3).int()
    out = bytearray(b"GIF89a" + struct.pack("<HHBBB", w, h, 0xF7, 0, 0) + bytes(pal.flatten().tolist()))
    out += b"\x21\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
    delay = max(1, round(100 / fps))
    for f in range(t):
        index = ((pix[f, :, None, :] - pal[None]) ** 2).sum(-1).argmin(-1).tolist()
        out += b"\x21\xf9\x04\x04" + struct.pack("<H", delay) + b"\x00\x00"
        out += b"\x2c" + struct.pack("<HHHHB", 0, 0, w, h, 0) + b"\x08"
        bits, nbits, data = 0, 0, bytearray()
        codes = [256]
        for i, c in enumerate(index):
            if i and i % 254 == 0:
                codes.append(256)
            codes.append(c)
        codes.append(257)
        for code in codes:
            bits |= code << nbits
            nbits += 9
            while nbits >= 8:
                data.append(bits & 0xFF)
                bits >>= 8
                nbits -= 8
        if nbits:
            data.append(bits & 0xFF)
        for i in range(0, len(data), 255):
            block = data[i : i + 255]
            out += bytes([len(block)]) + block
        out += b"\x00"
    out += b"\x3b"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(out))
    return path
