"""Do a run's slots say where their object is? A linear probe from slot to object centroid.

    python experiments/paper_tables/position_probe.py RUN [--frames 0 25 50 75] [--out OUT.json]

On the run's eval split (every episode, at each of ``--frames``), each labelled object is given
the slot whose attention mask holds most of its cells; a ridge regression (5-fold cross-validated)
then predicts the object's pixel centroid (row, column in [0, 1]) from that slot vector. Printed
per object: R^2 of the slot probe, and of the same probe on the mask's own centroid (the
attention-weighted mean of the cell coordinates, what the slot encoder knew of the position before
it wrote the slot). A slot that binds its object but whose probe R^2 is low does not tell the
decoder where to draw it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from decode_loop import cell_labels, emit

from torchrl_compas import keys as K
from torchrl_compas.training.runs import load_run


def ridge_r2(x: torch.Tensor, y: torch.Tensor, lam: float = 1e-2, folds: int = 5) -> float:
    """Cross-validated R^2 of a ridge regression ``x [M, F] -> y [M, 2]`` (features standardised)."""
    g = torch.Generator().manual_seed(0)
    order = torch.randperm(len(x), generator=g)
    x, y = x[order].double(), y[order].double()
    pred = torch.empty_like(y)
    for f in range(folds):
        test = torch.arange(len(x)) % folds == f
        xm, xs = x[~test].mean(0), x[~test].std(0).clamp_min(1e-6)
        ym = y[~test].mean(0)
        a = torch.cat([(x[~test] - xm) / xs, torch.ones(int((~test).sum()), 1, dtype=x.dtype)], 1)
        w = torch.linalg.solve(a.T @ a + lam * len(a) * torch.eye(a.shape[1], dtype=x.dtype), a.T @ (y[~test] - ym))
        b = torch.cat([(x[test] - xm) / xs, torch.ones(int(test.sum()), 1, dtype=x.dtype)], 1)
        pred[test] = b @ w + ym
    return float(1 - ((pred - y) ** 2).sum() / ((y - y.mean(0)) ** 2).sum())


def grid_coordinates(side: int) -> torch.Tensor:
    """``[side, side, 2]``: each cell's (row, column), scaled to [0, 1]."""
    r = torch.arange(side)
    return torch.stack(torch.meshgrid(r, r, indexing="ij"), -1).float() / max(side - 1, 1)


@torch.no_grad()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=str, help="a COMPAS run folder (with checkpoint.pt)")
    p.add_argument("--frames", type=int, nargs="+", default=[0, 25, 50, 75], help="frame indices per episode")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    wm, ds, _ = load_run(args.run)
    names = ds.object_names or {}
    episodes = ds.episodes()
    feats = {i: {"slot": [], "mask": [], "y": []} for i in names}
    with wm.fixed_slot_init(1):
        for a in range(0, ds.num_episodes, 50):
            eps = episodes[torch.arange(a, min(a + 50, ds.num_episodes))]
            for t in args.frames:
                tokens = wm.tokenizer.encode(eps[K.PIXELS][:, t])
                slots, attn = wm.slot_encoder.encode(tokens)  # [B, K, D], [B, K, N]
                side = int(tokens.shape[-1] ** 0.5)
                cells = cell_labels(eps["labels"][:, t], side)  # [B, N]
                rc = grid_coordinates(side).reshape(-1, 2)  # [N, 2]
                labels = eps["labels"][:, t].long()  # [B, S, S]
                grid = grid_coordinates(labels.shape[-1])  # [S, S, 2]
                for i in names:
                    on = cells == i  # [B, N]
                    px = labels == i
                    for b in torch.nonzero(on.any(1)).flatten().tolist():
                        k = int((attn[b] * on[b].float()).sum(1).argmax())
                        feats[i]["slot"].append(slots[b, k])
                        m = attn[b, k] / attn[b, k].sum()
                        feats[i]["mask"].append(m @ rc)
                        feats[i]["y"].append(grid[px[b]].mean(0))
    out = {"run": args.run, "frames": args.frames, "objects": {}}
    for i, name in names.items():
        f = feats[i]
        if len(f["y"]) < 20:
            continue
        y = torch.stack(f["y"])
        out["objects"][name] = {
            "samples": len(y),
            "slot_r2": round(ridge_r2(torch.stack(f["slot"]), y), 3),
            "mask_centroid_r2": round(ridge_r2(torch.stack(f["mask"]), y), 3),
        }
    emit(out, args.out)


if __name__ == "__main__":
    main()
