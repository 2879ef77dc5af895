"""The learning check (``torchrl_compas.training.learning_check``, what tests/test_learning.py
asserts) at several seeds, one JSON line each:
model and copy HITS@1 at 1 and 3 steps (pool 100, pessimistic ties), binding, the collapse
diagnostics and the seconds. Slot-encoder fields can be changed to compare variants.

    python experiments/seeds/learning_seeds.py 0 1 2 3 4 > results/learning-test/seeds-farthest-k4-850.jsonl
    # the former test's slot attention (learned keys with positions, Gaussian starting slots)
    python experiments/seeds/learning_seeds.py 0 1 --slots num_slots=5 fixed_keys=false key_position=1.0 \
        init=gaussian --steps 1700
    python experiments/seeds/learning_seeds.py 0 --out OUT  # + each seed's report and figures in OUT/seed0

Each line also has ``looks``: the model and copy HITS@1 and whether every criterion of the check
held (``learning_check.criteria``) at each of ``learning_check.CHECKS`` and at the end, and
``first_pass``, the first of those steps where all held (where the test stops).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.diagnostics import diagnose
from torchrl_compas.report import write_evaluation
from torchrl_compas.training.learning_check import STEPS, WARM, criteria, train_small_compas, two_object_splits


def _value(text: str):
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("seeds", type=int, nargs="+", help="the seeds to train, one after the other")
    parser.add_argument("--steps", type=int, default=STEPS, help="steps after the dVAE warm start")
    parser.add_argument("--warm", type=int, default=WARM, help="dVAE warm-start steps")
    parser.add_argument("--slots", nargs="*", default=[], metavar="FIELD=VALUE", help="SlotEncoderConfig fields")
    parser.add_argument("--out", type=Path, default=None, help="write each seed's report and figures to OUT/seedS")
    args = parser.parse_args(argv)
    slots = dict(item.split("=", 1) for item in args.slots)
    slots = {k: _value(v) for k, v in slots.items()}

    train, held = two_object_splits(Path(tempfile.mkdtemp()))
    for seed in args.seeds:
        t0 = time.perf_counter()
        looks = []

        def look(wm, step, looks=looks):
            r, d = evaluate(wm, held, horizons=[1, 3], seed=0), diagnose(wm, held)
            hits = {k: [round(r[k][h]["hits_at_1"], 3) for h in (1, 3)] for k in ("model", "copy")}
            looks.append({"step": step, **hits, "passes": all(criteria(r, d).values())})
            return False  # train on to the end: the curve, not the test's early stop

        wm = train_small_compas(train, args.steps, seed=seed, warm=args.warm, slots=slots, until=look)
        result, diag = evaluate(wm, held, horizons=[1, 3], seed=0), diagnose(wm, held)
        binding = result.get("binding", {})
        line = {
            "seed": seed,
            "steps": args.steps,
            "warm": args.warm,
            "slots": slots,
            "s": round(time.perf_counter() - t0, 1),
            "model": [round(result["model"][h]["hits_at_1"], 3) for h in (1, 3)],
            "copy": [round(result["copy"][h]["hits_at_1"], 3) for h in (1, 3)],
            "binding": {k: round(binding[k], 3) for k in ("fg_ari", "mbo", "own_slot_share") if k in binding},
            "looks": looks,
            "first_pass": next((look["step"] for look in looks if look["passes"]), None),
            "diag": {
                k: (round(v, 3) if isinstance(v, float) else v) for k, v in diag.items() if isinstance(v, (int, float))
            },
        }
        print(json.dumps(line), flush=True)
        if args.out is not None:
            result["diagnostics"] = diag
            write_evaluation(args.out / f"seed{seed}", result, wm, held, title=f"learning test, seed {seed}")


if __name__ == "__main__":
    main()
