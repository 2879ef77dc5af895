from __future__ import annotations

import torch

from torchrl_compas.foreground import background_colour, foreground_pixels


def test_foreground_is_what_differs_from_the_frames_most_common_colour():
    frames = torch.full((2, 3, 4, 4), 128, dtype=torch.uint8)  # grey backgrounds
    frames[0, 0, 1, 2] = 230  # a red-ish pixel in frame 0
    frames[1, :, 3, 3] = 140  # within the threshold (12/255 < 0.1): background
    frames[1, :, 0, :2] = 0  # a black bar in frame 1
    assert background_colour(frames).flatten(1).tolist() == [[128, 128, 128]] * 2
    fg = foreground_pixels(frames)
    assert fg.shape == (2, 4, 4) and fg.dtype == torch.bool
    assert fg[0].nonzero().tolist() == [[1, 2]] and fg[1].nonzero().tolist() == [[0, 0], [0, 1]]
    given = torch.zeros(2, 3, 1, 1, dtype=torch.int64)  # against black instead: every grey pixel
    assert foreground_pixels(frames, background=given)[0].sum() == 16
