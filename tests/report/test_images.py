from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image, ImageSequence

from torchrl_compas.report.images import (
    ASCII_ARROWS,
    CAPTION,
    action_label,
    caption_band,
    frame_strip,
    rollout_image,
    save_gif,
    save_png,
    slot_masks_image,
)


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


def test_every_panel_is_labelled_on_the_image(tmp_path):
    """Captions and row names are drawn on the picture itself (dark pixels in the white bands),
    and a caption count that does not match the panels is an error."""
    frames = torch.full((3, 3, 8, 8), 255, dtype=torch.uint8)  # white frames: only text is dark
    plain, captioned = frame_strip(frames, scale=2), frame_strip(frames, scale=2, captions=["a", "t+1", "goal"])
    assert captioned.shape == (plain.shape[0] + CAPTION, plain.shape[1], 3)
    for i in range(3):  # each panel's own caption sits over it
        assert (captioned[:CAPTION, i * 18 : i * 18 + 16] < 128).any(), i
    assert (caption_band(40, []) == 255).all()
    with pytest.raises(ValueError, match="3 frames but 2 captions"):
        frame_strip(frames, captions=["a", "b"])
    rollout = rollout_image(frames, frames, start=4)
    assert rollout.shape[1] > plain.shape[1] and (rollout[:, : rollout.shape[1] - plain.shape[1]] < 128).any()
    with_actions = rollout_image(frames, frames, start=4, actions=torch.eye(20)[[0, 5, 9]], env="shapes")
    assert with_actions.shape[0] == rollout.shape[0] + CAPTION  # a caption band of actions
    assert action_label(torch.eye(20)[5], "shapes", ASCII_ARROWS) == "obj 1 >"
    masks = slot_masks_image(frames, torch.full((3, 2, 4), 0.5), steps=[0, 5, 9])
    assert masks.shape[0] == CAPTION + 3 * 16 + 2 * 2
    path = save_gif(tmp_path / "c.gif", frames, scale=1, captions=["1", "2", "3"], panels=["truth", "prediction"])
    with Image.open(path) as im:
        assert im.size == (8, 8 + 2 * CAPTION)
