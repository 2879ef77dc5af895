"""Training and rollout speed of the C-SWM baselines on CPU, per env preset and action binding.

    python benchmarks/bench_baselines.py                # batch 1024 (C-SWM's), all presets
    python benchmarks/bench_baselines.py --batch 256 --presets shapes

(a) training samples/s (contrastive loss forward + backward + Adam step) at C-SWM's batch size;
(b) 10-step rollout frames/s at batch 100 (the evaluation's batches of episodes).

Medians over repeated runs; the table is printed and saved as JSON. Not a test: run it on a quiet
machine (the JSON records the load average).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot

from torchrl_compas.baselines import CSWMConfig, CSWMLoss, make_cswm_world_model

PRESETS = {"shapes": (CSWMConfig.shapes, OneHot(20)), "pong": (CSWMConfig.pong, OneHot(6)),
           "trifinger": (CSWMConfig.trifinger, Bounded(-1.0, 1.0, shape=(9,)))}  # fmt: skip


def _batch(cfg: CSWMConfig, spec, b: int) -> TensorDict:
    s = cfg.image_size
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
            "action": spec.rand((b,)).float(),
            ("next", "pixels"): torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8),
        },
        batch_size=[b],
    )


def _median(fn, reps: int) -> float:
    fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(preset: str, attention: str, batch: int, reps: int) -> dict:
    make_cfg, spec = PRESETS[preset]
    overrides = {"action_attention": attention}
    if attention != "none":
        overrides["action_binding"] = "copy"
    cfg = make_cfg(**overrides)
    torch.manual_seed(0)
    wm = make_cswm_world_model(cfg, spec)
    loss_fn = CSWMLoss(wm)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=5e-4)
    td = _batch(cfg, spec, batch)

    def step():
        out = loss_fn(td)
        optim.zero_grad(set_to_none=True)
        (out["loss_transition"] + out["loss_negative"]).backward()
        optim.step()

    train_s = _median(step, reps)
    wm.eval()
    start = TensorDict(pixels=td["pixels"][:100], batch_size=[100])
    actions = spec.rand((100, 10)).float()
    with torch.no_grad():
        roll_s = _median(lambda: wm.rollout(start, actions), reps)
    return {"preset": preset, "attention": attention, "batch": batch, "train_samples_per_s": batch / train_s,
            "rollout_frames_per_s": 100 * 10 / roll_s}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--presets", nargs="+", choices=sorted(PRESETS), default=["shapes", "pong", "trifinger"])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "bench_baselines.json")
    args = parser.parse_args()
    results = {"torch": torch.__version__, "threads": torch.get_num_threads(), "load_average_before": os.getloadavg(),
               "date": time.strftime("%Y-%m-%d %H:%M:%S"), "runs": []}  # fmt: skip
    print(f"C-SWM baselines on CPU ({results['threads']} threads), training batch {args.batch}")
    print(f"  {'preset':<10} {'attention':<9} {'train samples/s':>16} {'rollout frames/s':>17}")
    for preset in args.presets:
        for attention in ("none", "soft", "hard"):
            r = bench(preset, attention, args.batch, args.reps)
            results["runs"].append(r)
            print(f"  {preset:<10} {attention:<9} {r['train_samples_per_s']:>16.0f} {r['rollout_frames_per_s']:>17.0f}")
    results["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
