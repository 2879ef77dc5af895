"""Training-step cost of the main job's model before and after the binding settings, interleaved
in one process (so that both see the same machine load):

    python experiments/step_cost.py [--steps 30] [--rounds 3]

Prints the median seconds per full-model step (batch 64, 20 px Shapes) of K = 6 with learned keys
and of K = 7 and K = 8 with fixed identity keys, and each one's ratio to the first.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import torch

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.data import load_dataset
from torchrl_compas.training.helpers import action_spec_of


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--data", default="data/shapes-20px/train-1000x100-seed0")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    ds = load_dataset(args.data, horizon=1, batch_size=64, env="shapes")
    base = COMPASConfig.small(image_size=20)
    configs = {
        "K=6, learned keys": base,
        **{
            f"K={k}, fixed keys": dataclasses.replace(
                base, slots=dataclasses.replace(base.slots, num_slots=k, key_position=0.0, fixed_keys=True)
            )
            for k in (7, 8)
        },
    }
    models = {}
    for name, cfg in configs.items():
        torch.manual_seed(0)
        wm = make_compas_world_model(cfg, action_spec_of(ds))
        models[name] = (wm, COMPASLoss(wm), torch.optim.Adam(wm.parameters(), lr=1e-4))
    times = {name: [] for name in configs}
    for _ in range(args.rounds):
        for name, (_wm, loss_fn, opt) in models.items():
            batches = [ds.sample_transitions().reshape(-1) for _ in range(args.steps)]
            t0 = time.perf_counter()
            for batch in batches:
                out = loss_fn(batch)
                loss = sum(v for k, v in out.items() if k.startswith("loss_"))
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            times[name].append((time.perf_counter() - t0) / args.steps)
    med = {name: statistics.median(t) for name, t in times.items()}
    for name, t in med.items():
        print(f"{name}: {t * 1000:.1f} ms per step (rounds: {[round(x * 1000, 1) for x in times[name]]})")
    first, *others = med
    for name in others:
        print(f"ratio {name} / {first}: {med[name] / med[first]:.3f}")


if __name__ == "__main__":
    main()
