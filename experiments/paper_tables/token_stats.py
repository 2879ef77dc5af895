"""Which tokens draw each object, and how well the teacher-forced decoder predicts them.

    python experiments/paper_tables/token_stats.py RUN [--out OUT.json]

On the run's eval split at the evaluation's start frames (every episode, seed 0, as ``evaluate``):
per cell object (``decode_loop.cell_labels``: background, then each of the split's
``object_names``) the cells it covers per frame, the distinct codes that draw it, its four most
common codes with their share of all cells, the mean of ``f ** -0.5`` over its cells (``f`` a code's
share of all cells: the weight ``optim.rare_tokens_power=0.5`` gives it, before normalising), and
the share of its cells the decoder's L_t branch gets right when fed the real prefix (teacher
forcing). Prints one JSON object; ``--out`` also writes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from decode_loop import cell_labels, emit

from torchrl_compas import keys as K
from torchrl_compas.metrics.evaluate import draw_starts
from torchrl_compas.training.runs import load_run


@torch.no_grad()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=str, help="a COMPAS run folder (with checkpoint.pt)")
    p.add_argument("--starts-horizon", type=int, default=10, help="the eval's longest horizon (it draws the starts)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    wm, ds, _ = load_run(args.run)
    if not wm.predicts_tokens:
        raise SystemExit(f"{args.run!r} does not predict tokens (a C-SWM run or a slot-space head).")
    episodes, n = ds.episodes(), ds.num_episodes
    starts = draw_starts(n, ds.steps, args.starts_horizon, 0)
    net = wm.transformer.transformer
    tokens, cells, right = [], [], []
    with wm.fixed_slot_init(1):
        for a in range(0, n, 50):
            eps, s = episodes[torch.arange(a, min(a + 50, n))], starts[a : a + 50]
            rows = torch.arange(len(s))
            tok, slots = wm.encode_pixels(eps[K.PIXELS][rows, s])
            right.append(net(net.memory(slots, None), tok).argmax(-1) == tok)
            tokens.append(tok)
            cells.append(cell_labels(eps["labels"][rows, s], int(tok.shape[-1] ** 0.5)))
    tokens, cells, right = torch.cat(tokens), torch.cat(cells), torch.cat(right)
    count = torch.bincount(tokens.reshape(-1), minlength=wm.tokenizer.cfg.vocab_size).float()
    share = count / count.sum()
    weight = share[tokens].pow(-0.5)
    out = {"run": args.run, "frames": n, "codes_used": int((count > 0).sum()), "objects": {}}
    for i, name in [(0, "background"), *(ds.object_names or {}).items()]:
        m = cells == i
        if not m.any():
            continue
        codes = tokens[m]
        top = torch.bincount(codes, minlength=len(count)).topk(4).indices.tolist()
        out["objects"][name] = {
            "cells_per_frame": round(float(m.sum()) / n, 2),
            "distinct_codes": int(codes.unique().numel()),
            "top_codes_share_of_all_cells": {int(c): round(float(share[c]), 4) for c in top},
            "mean_rare_weight": round(float(weight[m].mean()), 2),
            "teacher_forced_right": round(float(right[m].float().mean()), 3),
        }
    emit(out, args.out)


if __name__ == "__main__":
    main()
