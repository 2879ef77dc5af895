"""Label an existing GIF's panels and frames on the image, upscaled (nearest): the README's GIFs were
written before the reports labelled them, from checkpoints that are not kept.

    python experiments/docs_figures/relabel_gif.py docs/shapes_rollout.gif --scale 4 \\
        --panels "ground truth" "COMPAS prediction" --captions "step {i} of {n} from one start frame"
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageSequence

from torchrl_compas.report.images import save_gif


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("gif", type=Path, help="the GIF to relabel (rewritten in place unless --out)")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: over GIF)")
    parser.add_argument("--scale", type=int, default=1, help="integer upscaling (nearest)")
    parser.add_argument("--panels", nargs="+", default=None, help="names of the equal-width panels, left to right")
    parser.add_argument(
        "--captions", default=None, help="each frame's caption; {i} is its number (from 1), {n} the count"
    )
    parser.add_argument("--last", default=None, help="the last frame's caption instead (e.g. the outcome)")
    args = parser.parse_args()
    if args.scale < 1:
        raise SystemExit(f"--scale must be >= 1; got {args.scale}.")
    with Image.open(args.gif) as im:
        duration = im.info.get("duration", 250)
        frames = [
            torch.from_numpy(np.asarray(f.convert("RGB")).copy()).permute(2, 0, 1) for f in ImageSequence.Iterator(im)
        ]
    n = len(frames)
    captions = None
    if args.captions is not None:
        captions = [args.captions.format(i=i + 1, n=n) for i in range(n)]
        if args.last is not None:
            captions[-1] = args.last
    out = args.out or args.gif
    save_gif(out, torch.stack(frames), fps=max(1, round(1000 / duration)), scale=args.scale, captions=captions,
             panels=args.panels)  # fmt: skip
    with Image.open(out) as im:
        print(f"{out}: {n} frames, {im.size[0]}x{im.size[1]} px")


if __name__ == "__main__":
    main()
