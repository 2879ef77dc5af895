from __future__ import annotations

import torch

from torchrl_compas.viz import _palette, frame_strip, save_gif, save_png


def _gif_frames(data: bytes, w: int, h: int) -> list[list[int]]:
    """Decode the palette indices of our GIFs (9-bit codes, clear every 254 literals)."""
    frames, i = [], 13 + 3 * 256  # header, logical screen descriptor, global palette
    while data[i] == 0x21 or data[i] == 0x2C:
        if data[i] == 0x21:  # extension: skip its sub-blocks
            i += 2
            while data[i]:
                i += data[i] + 1
            i += 1
            continue
        i += 10 + 1  # image descriptor + LZW minimum code size
        stream = bytearray()
        while data[i]:
            stream += data[i + 1 : i + 1 + data[i]]
            i += data[i] + 1
        i += 1
        bits = int.from_bytes(stream, "little")
        codes = [(bits >> (9 * k)) & 0x1FF for k in range(len(stream) * 8 // 9)]
        pixels = [c for c in codes[: codes.index(257)] if c != 256]
        assert len(pixels) == w * h
        frames.append(pixels)
    assert data[i] == 0x3B
    return frames


def test_gif_round_trip(tmp_path):
    frames = torch.randint(0, 256, (3, 3, 8, 8), dtype=torch.uint8)
    data = save_gif(tmp_path / "a.gif", frames, scale=1).read_bytes()
    assert data[:6] == b"GIF89a"
    pal = _palette().int()
    pix = frames.permute(0, 2, 3, 1).reshape(3, -1, 3).int()
    expected = ((pix[:, :, None] - pal[None, None]) ** 2).sum(-1).argmin(-1)
    assert _gif_frames(data, 8, 8) == expected.tolist()


def test_png_and_strip(tmp_path):
    frames = torch.zeros(2, 3, 4, 4, dtype=torch.uint8)
    frames[1, 0] = 255
    strip = frame_strip(frames, gap=1)
    assert strip.shape == (4, 9, 3) and (strip[:, 5:, 0] == 255).all() and (strip[:, :4] == 0).all()
    data = save_png(tmp_path / "s.png", strip).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and b"IHDR" in data and data.endswith(b"IEND\xaeB`\x82")
