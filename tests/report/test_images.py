from __future__ import annotations

import numpy as np
import torch
from PIL import Image, ImageSequence

from torchrl_compas.report.images import frame_strip, save_gif, save_png


def _few_colours(t: int, h: int, w: int, seed: int = 0) -> torch.Tensor:
    """Frames ``uint8 [t, 3, h, w]`` drawn from 12 colours, like our envs' renders."""
    g = torch.Generator().manual_seed(seed)
    palette = torch.randint(0, 256, (12, 3), generator=g, dtype=torch.uint8)
    return palette[torch.randint(0, 12, (t, h, w), generator=g)].permute(0, 3, 1, 2).contiguous()


def test_gif_round_trips_through_pillow(tmp_path):
    frames = _few_colours(4, 8, 10)
    path = save_gif(tmp_path / "a.gif", frames, fps=5, scale=1)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.info.get("loop") == 0 and im.info.get("duration") == 200
        decoded = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert len(decoded) == 4
    for got, want in zip(decoded, frames, strict=True):
        assert np.array_equal(got, want.permute(1, 2, 0).numpy())
    scaled = save_gif(tmp_path / "b.gif", frames.float() / 255, scale=2)
    with Image.open(scaled) as im:
        assert im.size == (20, 16)


def test_png_round_trips_through_pillow(tmp_path):
    frames = torch.zeros(2, 3, 4, 4, dtype=torch.uint8)
    frames[1, 0] = 255
    strip = frame_strip(frames, gap=1)
    assert strip.shape == (4, 9, 3) and (strip[:, 5:, 0] == 255).all() and (strip[:, :4] == 0).all()
    image = torch.randint(0, 256, (5, 7, 3), dtype=torch.uint8)
    with Image.open(save_png(tmp_path / "s.png", image)) as im:
        assert im.format == "PNG" and im.mode == "RGB" and np.array_equal(np.asarray(im), image.numpy())
