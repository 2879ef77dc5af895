"""Binding of k-means slot attention for several settings, on one run's trained dVAE.

With ``slot_init=farthest`` and fixed keys, which tokens a slot takes depends only on the
tokens (the dVAE) and the keys, never on a trained weight; so a run's dVAE is enough to measure
the binding each (keys, K, key_position) would give, without training one model per setting.

    python experiments/binding_sweep.py /work/runs/s3/push-app --frames 400 \
        --settings random:8:0 appearance:8:0 appearance:7:0 appearance:8:0.5
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import torch

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import load_dataset
from torchrl_compas.envs import LABEL_NAMES
from torchrl_compas.metrics.binding import binding_metrics, summarize
from torchrl_compas.training.checkpoint import load_checkpoint
from torchrl_compas.training.config import dataset_path
from torchrl_compas.training.helpers import action_spec_of


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--settings", nargs="+", default=["random:8:0", "appearance:8:0"],
                        help="KEYS:K:KEY_POSITION, KEYS random or appearance")  # fmt: skip
    parser.add_argument("--data-root", default=None)
    args = parser.parse_args()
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
    rows = []
    for setting in args.settings:
        keys, k, w = setting.split(":")
        slots = replace(
            wm.config.slots, num_slots=int(k), key_position=float(w), init="farthest",
            fixed_keys=True, appearance_keys=keys == "appearance",
        )  # fmt: skip
        probe = make_compas_world_model(replace(wm.config, slots=slots), action_spec_of(dataset))
        probe.tokenizer.load_state_dict(wm.tokenizer.state_dict())
        probe.observe_appearance(wm.tokenizer.to_float(seen), seen_tokens)  # one batch: exact means
        with torch.no_grad():
            _, attn = probe.slot_encoder.encode(tokens)
        summary = summarize([binding_metrics(attn, labels)], names)
        rows.append({"setting": setting, **summary})
        print(json.dumps(rows[-1]))


if __name__ == "__main__":
    main()
