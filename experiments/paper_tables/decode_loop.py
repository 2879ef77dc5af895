"""Where a COMPAS run loses against copying: its decoder's own reconstruction, or its dynamics.

    python experiments/paper_tables/decode_loop.py RUN [--horizons 1 5] [--out OUT.json]

On the run's eval split, every episode in the pool and the evaluation's start frames (seed 0, as
``evaluate``), pessimistic ties:

- ``h = 0``: the decoder's L_t branch (the no-op token) generates the start frame's tokens from its
  own slots; the regenerated tokens are re-encoded and ranked against the start frames' slots. A
  lossless decode loop gives HITS@1 1.0; what it loses here, every rollout step loses again.
- ``h >= 1``: the rollout's tokens and re-encoded slots against the real frames', beside copying
  the start frame.

Token accuracy is split by what the real frame shows in each token's cell (a cell belongs to an
object when at least a quarter of its pixels carry the object's label): background, every
object of the split's ``object_names``, and the cells whose token changed since the start frame
(where copying is wrong by definition). Prints one JSON object; ``--out`` also writes it.

``--finetune STEPS [--input-mask P]`` first trains the decoder alone on the run's train split for
STEPS more steps (its L_t and L_t+1 terms at the paper's weights, Adam at ``--lr``; the dVAE and
the slot encoder frozen, as the slots then stay the ones measured), with share P of its
teacher-forced inputs hidden: does a decoder that cannot lean on its prefix regenerate the frame
better? ``--input-mask 0`` is the control (the same steps, plain teacher forcing).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from torchrl_compas import keys as K
from torchrl_compas.data import load_dataset
from torchrl_compas.metrics.evaluate import draw_starts
from torchrl_compas.metrics.matching import slot_distance_matrix
from torchrl_compas.metrics.ranking import hits_at_k, mean_reciprocal_rank
from torchrl_compas.objectives import COMPASLoss
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.loop import train_step
from torchrl_compas.training.runs import load_run


def cell_labels(labels: torch.Tensor, side: int) -> torch.Tensor:
    """``labels uint8 [B, S, S]`` -> ``int64 [B, side * side]``: each token cell's object (the most
    common non-zero label when it covers at least a quarter of the cell's pixels), else 0."""
    b, s, _ = labels.shape
    c = s // side
    cells = labels.long().reshape(b, side, c, side, c).permute(0, 1, 3, 2, 4).reshape(b, side * side, c * c)
    top = int(labels.max()) + 1
    counts = torch.nn.functional.one_hot(cells, top).sum(2)  # [B, N, top]
    counts[..., 0] = 0
    best, arg = counts.max(-1)
    return torch.where(best * 4 >= c * c, arg, torch.zeros_like(arg))


def emit(result: dict, out: Path | None) -> None:
    """Print ``result`` as JSON; with ``out``, also write it there (its folder made if needed)."""
    text = json.dumps(result, indent=1)
    print(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")


def token_accuracy(pred: torch.Tensor, real: torch.Tensor, cells: torch.Tensor, start: torch.Tensor, names) -> dict:
    """Share of ``pred`` equal to ``real`` (``int64 [P, N]``) over all cells, per cell object and
    on the cells whose real token differs from the ``start`` frame's."""
    hit = pred == real
    out = {"all": float(hit.float().mean()), "background": float(hit[cells == 0].float().mean())}
    for i, name in names.items():
        m = cells == i
        if m.any():
            out[name] = float(hit[m].float().mean())
    changed = real != start
    out["changed"] = float(hit[changed].float().mean()) if changed.any() else None
    out["changed_share"] = float(changed.float().mean())
    return out


def rank(target: torch.Tensor, pred: torch.Tensor) -> dict:
    d = slot_distance_matrix(target.float(), pred.float())
    return {"hits_at_1": hits_at_k(d, 1, "pessimistic"), "mrr": mean_reciprocal_rank(d, "pessimistic")}


def finetune_decoder(wm, cfg: dict, steps: int, input_mask: float, lr: float) -> float:
    """Train ``wm``'s decoder alone for ``steps`` steps (see the module docstring); returns the
    mean of its last 50 losses. Leaves ``wm`` in eval mode with input masking off."""
    train = load_dataset(dataset_path(cfg, "train"), horizon=1, batch_size=int(cfg["optim"]["batch_size"]),
                         env=cfg["env"]["name"])  # fmt: skip
    net = wm.transformer.transformer
    for prm in wm.parameters():
        prm.requires_grad_(False)
    for prm in net.parameters():
        prm.requires_grad_(True)
    net.cfg = dataclasses.replace(net.cfg, input_mask=input_mask)
    loss_fn = COMPASLoss(wm, reconstruction_coef=0.0)  # the tokens' terms at the paper's 0.2 / 0.8
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    frozen = {k: v.clone() for k, v in wm.slot_encoder.state_dict().items()}  # its appearance keys too
    wm.train()
    wm.tokenizer.eval()
    wm.slot_encoder.eval()
    losses = []
    for _ in range(steps):
        _, loss = train_step(loss_fn, train.sample_transitions().reshape(-1), opt, grad_clip=1.0)
        losses.append(float(loss.detach()))
    wm.slot_encoder.load_state_dict(frozen)  # COMPASLoss updates appearance keys in training mode
    net.cfg = dataclasses.replace(net.cfg, input_mask=0.0)
    wm.eval()
    return sum(losses[-50:]) / max(1, len(losses[-50:]))


@torch.no_grad()
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=str, help="a COMPAS run folder (with checkpoint.pt)")
    p.add_argument("--horizons", type=int, nargs="+", default=[1, 5], help="rollout steps measured (h = 0 always)")
    p.add_argument("--batch", type=int, default=50, help="episodes per batch")
    p.add_argument("--starts-horizon", type=int, default=10, help="the eval's longest horizon (it draws the starts)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    p.add_argument("--finetune", type=int, default=0, help="decoder-only training steps first (0: none)")
    p.add_argument("--input-mask", type=float, default=0.0, help="share of decoder inputs hidden while fine-tuning")
    p.add_argument("--lr", type=float, default=2e-4, help="the fine-tuning's Adam learning rate")
    p.add_argument("--seed", type=int, default=0, help="seeds the fine-tuning's batches and masks")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    wm, ds, cfg = load_run(args.run)
    if not wm.predicts_tokens:
        raise SystemExit(f"{args.run!r} does not predict tokens (a C-SWM run or a slot-space head): nothing to decode.")
    finetune = None
    if args.finetune > 0:
        torch.manual_seed(args.seed)
        t0 = time.perf_counter()
        with torch.enable_grad():
            last = finetune_decoder(wm, cfg, args.finetune, args.input_mask, args.lr)
        finetune = {"steps": args.finetune, "input_mask": args.input_mask, "lr": args.lr, "seed": args.seed,
                    "final_loss": last, "seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
    names = ds.object_names or {}
    horizons = sorted(set(args.horizons))
    h_max = horizons[-1]
    episodes = ds.episodes()
    n = ds.num_episodes
    starts = draw_starts(n, ds.steps, max(args.starts_horizon, h_max), 0)
    acc = {h: {"pred": [], "real": [], "cells": []} for h in [0, *horizons]}
    slots = {h: {"pred": [], "target": []} for h in [0, *horizons]}
    start_tokens, start_slots = [], []  # the copy baseline's prediction at every horizon
    with wm.fixed_slot_init(1):
        for a in range(0, n, args.batch):
            idx, s = torch.arange(a, min(a + args.batch, n)), starts[a : a + args.batch]  # the pool: every episode
            eps = episodes[idx]
            rows = torch.arange(len(idx))
            tok0, slots0 = wm.encode_pixels(eps[K.PIXELS][rows, s])
            start_tokens.append(tok0)
            start_slots.append(slots0)
            side = int(tok0.shape[-1] ** 0.5)
            recon = wm.transformer.generate(slots0, None)
            recon_slots = wm.token_transition.encode_tokens(recon)
            actions = torch.stack([eps[K.ACTION][rows, s + j] for j in range(h_max)], dim=1).float()
            out = wm.rollout(TensorDict({wm.keys.slots: slots0}, batch_size=[len(idx)]), actions)
            for h in [0, *horizons]:
                tok_h, slots_h = (tok0, slots0) if h == 0 else wm.encode_pixels(eps[K.PIXELS][rows, s + h])
                acc[h]["pred"].append(recon if h == 0 else out.get(wm.keys.tokens)[:, h - 1])
                acc[h]["real"].append(tok_h)
                acc[h]["cells"].append(cell_labels(eps["labels"][rows, s + h], side))
                slots[h]["pred"].append(recon_slots if h == 0 else out.get(wm.keys.slots)[:, h - 1])
                slots[h]["target"].append(slots_h)
    start_tok, start_sl = torch.cat(start_tokens), torch.cat(start_slots)
    result = {"run": args.run, "finetune": finetune, "pool": n, "ties": "pessimistic", "horizons": {}}
    for h in [0, *horizons]:
        t = {k: torch.cat(v) for k, v in acc[h].items()}
        sl = {k: torch.cat(v) for k, v in slots[h].items()}
        row = {
            "model_tokens": token_accuracy(t["pred"], t["real"], t["cells"], start_tok, names),
            "model_rank": rank(sl["target"], sl["pred"]),
        }
        if h > 0:
            row["copy_tokens"] = token_accuracy(start_tok, t["real"], t["cells"], start_tok, names)
            row["copy_rank"] = rank(sl["target"], start_sl)
        result["horizons"][h] = row
    emit(result, args.out)


if __name__ == "__main__":
    main()
