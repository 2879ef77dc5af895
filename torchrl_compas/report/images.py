"""Image output through Pillow (PNG, looping GIF) and the frame layouts the reports draw, every
panel labelled on the image itself (what it shows: ground truth, prediction, goal, imagined step k,
a slot), so a picture read on its own says what it is."""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont

from torchrl_compas.io.files import atomic_output

CAPTION = 12
"""Height in pixels of a caption band (Pillow's default font)."""

ARROWS = "↑→↓←"
"""2D Shapes' directions (up, right, down, left: envs/shapes.py DIRECTIONS) in action labels."""
ASCII_ARROWS = "^>v<"
"""The same in ASCII, which every font draws."""


@cache
def _font() -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    return ImageFont.load_default()


def _text_width(text: str) -> int:
    return int(ImageDraw.Draw(Image.new("RGB", (1, 1))).textlength(text, font=_font()))


def caption_band(width: int, captions: Sequence[tuple[int, int, str]], height: int = CAPTION) -> torch.Tensor:
    """A white band ``uint8 [height, width, 3]`` with each ``(x0, x1, text)`` centred over the
    columns ``x0 .. x1`` in black (cut to fit when wider)."""
    band = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(band)
    for x0, x1, text in captions:
        while text and _text_width(text) > x1 - x0 + 2:  # a caption never runs into the next panel
            text = text[:-1]
        x = x0 + max(0, (x1 - x0 - _text_width(text)) // 2)
        draw.text((x, -1), text, fill=(0, 0, 0), font=_font())
    return torch.from_numpy(np.asarray(band).copy())


def label_rows(rows: Sequence[torch.Tensor], names: Sequence[str], gap: int = 2) -> torch.Tensor:
    """Stack images ``uint8 [H_i, W, 3]`` with a white gap, each with its name in a white column
    on its left: ``uint8 [sum H_i + gaps, L + W, 3]``."""
    if len(rows) != len(names):
        raise ValueError(f"{len(rows)} rows but {len(names)} names.")
    left = max(_text_width(n) for n in names) + 6
    out = []
    for row, name in zip(rows, names, strict=True):
        column = Image.new("RGB", (left, row.shape[0]), (255, 255, 255))
        ImageDraw.Draw(column).text((2, max(0, row.shape[0] // 2 - 6)), name, fill=(0, 0, 0), font=_font())
        labelled = torch.cat([torch.from_numpy(np.asarray(column).copy()), row], dim=1)
        out += [labelled, torch.full((gap, labelled.shape[1], 3), 255, dtype=torch.uint8)]
    return torch.cat(out[:-1])


def frame_strip(
    frames: torch.Tensor, gap: int = 2, scale: int = 1, captions: Sequence[str] | None = None
) -> torch.Tensor:
    """Lay frames side by side.

    Args:
        frames: ``uint8 [T, 3, H, W]`` (or float in ``[0, 1]``).
        gap: white pixels between frames.
        scale: integer upscaling (nearest) for small frames.
        captions: one per frame, drawn in a band of :data:`CAPTION` pixels above it.

    Returns:
        ``uint8 [H * scale, T * (W * scale + gap) - gap, 3]`` (``CAPTION`` rows more with
        captions), ready for :func:`save_png`.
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
    if captions is not None:
        if len(captions) != t:
            raise ValueError(f"{t} frames but {len(captions)} captions.")
        out = torch.cat([caption_band(out.shape[1], panel_spans(captions, w, gap)), out])
    return out


def panel_spans(captions: Sequence[str], width: int, gap: int = 2) -> list[tuple[int, int, str]]:
    """``(x0, x1, caption)`` of each panel of a :func:`frame_strip` whose panels are ``width``
    pixels wide (after scaling) with ``gap`` pixels between them: :func:`caption_band`'s input."""
    return [(i * (width + gap), i * (width + gap) + width, c) for i, c in enumerate(captions)]


def save_png(path: str | Path, image: torch.Tensor) -> Path:
    """Write ``uint8 [H, W, 3]`` as an 8-bit RGB PNG (Pillow)."""
    if image.dtype != torch.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"image must be uint8 [H, W, 3]; got {image.dtype} {list(image.shape)}.")
    with atomic_output(path) as tmp:
        Image.fromarray(image.contiguous().numpy(), mode="RGB").save(tmp, format="PNG", optimize=True)
    return Path(path)


def slot_masks_image(
    frames: torch.Tensor, attention: torch.Tensor, scale: int = 2, steps: Sequence[int] | None = None
) -> torch.Tensor:
    """Slot attention maps over frames, as the paper's Figure 3: one row per frame, the frame then
    each slot's mask applied to it; columns captioned ("frame", "slot 1", ...), rows named by
    their time step.

    Args:
        frames: ``uint8 [T, 3, H, W]``.
        attention: ``[T, K, N]`` slot attention over the ``N = (H/4) * (W/4)`` tokens.
        scale: integer upscaling of the frames.
        steps: each row's time step in its episode (default ``0 .. T - 1``).

    Returns:
        ``uint8 [CAPTION + T * H' + gaps, L + (K + 1) * W', 3]``.
    """
    t, _, h, w = frames.shape
    k, n = attention.shape[1:]
    g = int(round(n**0.5))
    masks = attention.float().reshape(t, k, 1, g, g)
    masks = torch.nn.functional.interpolate(masks.flatten(0, 1), size=(h, w), mode="nearest").view(t, k, 1, h, w)
    base = frames.float()[:, None]  # [T, 1, 3, H, W]
    shaded = (base * (0.15 + 0.85 * masks)).round().clamp(0, 255).to(torch.uint8)  # [T, K, 3, H, W]
    captions = ["frame", *(f"slot {j + 1}" for j in range(k))]  # over the first row only
    rows = [
        frame_strip(torch.cat([frames[i : i + 1], shaded[i]]), scale=scale, captions=captions if i == 0 else None)
        for i in range(t)
    ]
    steps = list(range(t)) if steps is None else [int(s) for s in steps]
    return label_rows(rows, [f"t={s}" for s in steps])


def action_label(action: torch.Tensor, env: str | None = None, arrows: str = ARROWS) -> str:
    """A short label for one action ``[A]``: object and arrow on 2D Shapes (one-hot of
    ``4 * object + direction``), the index for other discrete actions, the norm for continuous ones.
    ``arrows`` spell the four directions (:data:`ASCII_ARROWS` for the bitmap font of the PNGs).

    Examples:
        >>> action_label(torch.eye(20)[9], "shapes"), action_label(torch.eye(6)[2], "pong")
        ('obj 2 →', 'a=2')
        >>> action_label(torch.tensor([0.3, -0.4]), "trifinger_push")
        '|a|=0.50'
    """
    a = action.detach().float().cpu()
    discrete = bool(((a == 0) | (a == 1)).all()) and float(a.sum()) == 1.0
    if not discrete:
        return f"|a|={float(a.norm()):.2f}"
    index = int(a.argmax())
    if env == "shapes":
        return f"obj {index // 4} {arrows[index % 4]}"
    return f"a={index}"


def rollout_image(
    real: torch.Tensor,
    predicted: torch.Tensor,
    scale: int = 2,
    start: int = 0,
    actions: torch.Tensor | None = None,
    env: str | None = None,
) -> torch.Tensor:
    """Real frames above predicted ones, ``[T, 3, H, W]`` each -> a ``uint8 [H', W', 3]`` image:
    rows "ground truth" and "prediction", columns captioned by their time step (``t=start+1`` is
    the first prediction from frame ``start``) and, given ``actions [T, A]``, the action that led
    to each (:func:`action_label` for ``env``)."""
    steps = [f"t={start + k + 1}" for k in range(len(real))]
    top = frame_strip(real, scale=scale, captions=steps)
    if actions is not None:
        labels = [action_label(a, env, ASCII_ARROWS) for a in actions]
        band = caption_band(top.shape[1], panel_spans(labels, real.shape[-1] * scale))
        top = torch.cat([top[:CAPTION], band, top[CAPTION:]])
    bottom = frame_strip(predicted, scale=scale)
    return label_rows([top, bottom], ["ground truth", "prediction"], gap=4)


def save_gif(
    path: str | Path,
    frames: torch.Tensor,
    fps: int = 4,
    scale: int = 2,
    captions: Sequence[str] | None = None,
    panels: Sequence[str] | None = None,
) -> Path:
    """Write frames ``[T, 3, H, W]`` (``uint8``, or float in ``[0, 1]``) as a looping GIF (Pillow,
    an adaptive palette per frame: exact for frames of at most 256 colours).

    Args:
        path: the file.
        frames: ``[T, 3, H, W]``.
        fps: frames per second.
        scale: integer upscaling (nearest).
        captions: one per frame (e.g. ``"step 3"``), in a band above it.
        panels: names of equal-width panels laid side by side in every frame (e.g. ``["ground
            truth", "prediction"]``), in a band above them.
    """
    if frames.is_floating_point():
        frames = (frames.clamp(0, 1) * 255).round().to(torch.uint8)
    if frames.ndim != 4 or frames.shape[1] != 3 or frames.shape[0] == 0:
        raise ValueError(f"frames must be a non-empty [T, 3, H, W]; got {list(frames.shape)}.")
    if captions is not None and len(captions) != len(frames):
        raise ValueError(f"{len(frames)} frames but {len(captions)} captions.")
    frames = frames.repeat_interleave(scale, -1).repeat_interleave(scale, -2)
    width = frames.shape[-1]
    bands = []
    if panels is not None:
        step = width / len(panels)
        spans = [(round(i * step), round((i + 1) * step), name) for i, name in enumerate(panels)]
        bands.append(caption_band(width, spans).permute(2, 0, 1))
    rows = []
    for i, frame in enumerate(frames):
        extra = [caption_band(width, [(0, width, captions[i])]).permute(2, 0, 1)] if captions is not None else []
        rows.append(torch.cat([*extra, *bands, frame], dim=1))
    frames = torch.stack(rows)
    images = [Image.fromarray(f.permute(1, 2, 0).contiguous().numpy(), mode="RGB") for f in frames]
    paletted = [im.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for im in images]
    with atomic_output(path) as tmp:
        paletted[0].save(tmp, format="GIF", save_all=True, append_images=paletted[1:], loop=0,
                         duration=max(10, round(1000 / fps)), disposal=1, optimize=False)  # fmt: skip
    return Path(path)
