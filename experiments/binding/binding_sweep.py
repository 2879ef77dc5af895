"""Binding of k-means slot attention for several settings, on one run's trained dVAE.

With ``slot_init=farthest`` and fixed keys, which tokens a slot takes depends only on the
tokens (the dVAE) and the keys, never on a trained weight; so a run's dVAE is enough to measure
the binding each (keys, K, key_position) would give, without training one model per setting.

    python experiments/binding/binding_sweep.py runs/push-app --frames 400 \
        --settings random:8:0 appearance:8:0 appearance:7:0 appearance:8:0.5

Prints the dVAE's token use and one JSON line per setting; ``--out`` also writes them as one JSON
record. Outputs: ``results/binding-push-pong/*.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import torch

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import load_dataset
from torchrl_compas.envs import LABEL_NAMES
from torchrl_compas.io.checkpoint import load_checkpoint
from torchrl_compas.metrics.binding import binding_metrics, cell_labels, summarize
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.helpers import action_spec_of


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=str, help="a run folder (with checkpoint.pt): its dVAE is read")
    parser.add_argument("--frames", type=int, default=400, help="eval frames, evenly spaced")
    parser.add_argument("--settings", type=str, nargs="+", default=["random:8:0", "appearance:8:0"],
                        help="KEYS:K:KEY_POSITION; KEYS: random, appearance or hue")  # fmt: skip
    parser.add_argument("--data-root", type=str, default=None, help="the datasets' root, if not the run's")
    parser.add_argument("--out", type=str, default=None, help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    words = sys.argv[1:] if argv is None else list(argv)
    torch.set_num_threads(1)
    saved = load_checkpoint(f"{args.run_dir}/checkpoint.pt")
    cfg = saved["config"]
    if args.data_root is not None:
        cfg["env"]["data_root"] = args.data_root
    dataset = load_dataset(dataset_path(cfg, "eval"), env=cfg["env"]["name"])
    wm = make_compas_world_model(COMPASConfig.from_dict(saved["model_config"]), action_spec_of(dataset)).eval()
    prefix = "tokenizer."  # only the dVAE: which tokens a k-means slot takes depends on nothing else
    wm.tokenizer.load_state_dict({k[len(prefix) :]: v for k, v in saved["model"].items() if k.startswith(prefix)})
    train = load_dataset(dataset_path(cfg, "train"), env=cfg["env"]["name"]).data
    seen = train["pixels"][torch.linspace(0, train.shape[0] - 1, 2000).long()]
    with torch.no_grad():
        seen_tokens = wm.tokenizer.encode(seen)
    data = dataset.data
    idx = torch.linspace(0, data.shape[0] - 1, args.frames).long()
    pixels, labels = data["pixels"][idx], data["labels"][idx]
    with torch.no_grad():
        tokens = wm.tokenizer.encode(pixels)
    names = LABEL_NAMES.get(cfg["env"]["name"])
    cells = cell_labels(labels.long(), int(round(tokens.shape[1] ** 0.5))).flatten(1)  # [F, N]
    token_use = {}  # which token ids each label's cells get: shared ids cannot be parted by token keys
    for label in cells.unique().tolist():
        ids, counts = tokens[cells == label].unique(return_counts=True)
        top = counts.argsort(descending=True)[:5]
        name = "background" if label == 0 else (names or {}).get(label, str(label))
        token_use[name] = {int(i): int(c) for i, c in zip(ids[top], counts[top], strict=True)}
    distinct = sum(row.unique().numel() for row in tokens) / tokens.shape[0]
    print(json.dumps({"distinct_tokens_per_frame": distinct, "top_tokens_by_label": token_use}))
    rows = []
    for setting in args.settings:
        keys, k, w = setting.split(":")
        slots = replace(
            wm.config.slots, num_slots=int(k), key_position=float(w), init="farthest",
            fixed_keys=True, appearance_keys=keys in ("appearance", "hue"), appearance_hue=keys == "hue",
        )  # fmt: skip
        probe = make_compas_world_model(replace(wm.config, slots=slots), action_spec_of(dataset))
        probe.tokenizer.load_state_dict(wm.tokenizer.state_dict())
        probe.observe_appearance(wm.tokenizer.to_float(seen), seen_tokens)  # one batch: exact means
        with torch.no_grad():
            _, attn = probe.slot_encoder.encode(tokens)
        summary = summarize([binding_metrics(attn, labels)], names)
        rows.append({"setting": setting, **summary})
        print(json.dumps(rows[-1]))
    if args.out is not None:
        record = {
            "command": "python experiments/binding/binding_sweep.py " + " ".join(words),
            "run_dir": args.run_dir,
            "step": int(saved["step"]),
            "frames": args.frames,
            "protocol": "eval split, frames evenly spaced; appearance keys from 2000 train frames",
            "distinct_tokens_per_frame": distinct,
            "top_tokens_by_label": token_use,
            "rows": rows,
        }
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
