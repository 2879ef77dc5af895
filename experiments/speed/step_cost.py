"""Training-step cost of the main job's model before and after the binding settings, interleaved
in one process (so that both see the same machine load):

    python experiments/speed/step_cost.py [--steps 30] [--rounds 3]

Prints the median seconds per full-model step (``train_step``, batch 64, 20 px Shapes) of K = 6
with learned keys and of K = 7 and K = 8 with fixed identity keys, and each one's ratio to the
first. Outputs: stdout only; no file under ``results/``.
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
from torchrl_compas.training.loop import train_step


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=30, help="timed steps per model and round")
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (the median is reported)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--data", type=str, default="data/shapes-20px/train-1000x100-seed0", help="a 20 px Shapes split")
    args = p.parse_args(argv)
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
                train_step(loss_fn, batch, opt)
            times[name].append((time.perf_counter() - t0) / args.steps)
    med = {name: statistics.median(t) for name, t in times.items()}
    for name, t in med.items():
        print(f"{name}: {t * 1000:.1f} ms per step (rounds: {[round(x * 1000, 1) for x in times[name]]})")
    first, *others = med
    for name in others:
        print(f"ratio {name} / {first}: {med[name] / med[first]:.3f}")


if __name__ == "__main__":
    main()
