"""The learning test's protocol for several seeds, one JSON line each (model and copy HITS@1 at 1
and 3 steps, the collapse diagnostics, the training seconds).

    LEARNING_TEST_BF16=0 python results/learning-test/seeds.py 0 1 2 > results/learning-test/seeds-fp32.jsonl
"""

from __future__ import annotations

import json
import sys
import tempfile
import time

sys.path.insert(0, "tests")  # run from the repository root
import test_learning as T  # noqa: E402

from torchrl_compas.data import collect_dataset, load_dataset  # noqa: E402
from torchrl_compas.metrics import evaluate  # noqa: E402
from torchrl_compas.metrics.diagnostics import diagnose  # noqa: E402

root = tempfile.mkdtemp()
two = {"num_objects": 2}
train = collect_dataset("shapes", root + "/train", episodes=300, steps=30, seed=0, image_size=20, progress=False,
                        env_kwargs=two)  # fmt: skip
held = collect_dataset("shapes", root + "/eval", episodes=100, steps=10, seed=1, image_size=20, progress=False,
                       env_kwargs=two)  # fmt: skip
train = load_dataset(train, horizon=1, batch_size=64, env="shapes")
held = load_dataset(held, horizon=1, batch_size=64, env="shapes")
for seed in [int(s) for s in sys.argv[1:]]:
    t0 = time.perf_counter()
    wm = T.train_small_compas(train, T.STEPS, seed=seed, num_slots=4)
    result, diag = evaluate(wm, held, horizons=[1, 3], seed=0), diagnose(wm, held)
    line = {
        "seed": seed,
        "bf16": T.BF16,
        "s": round(time.perf_counter() - t0, 1),
        "model": [result["model"][h]["hits_at_1"] for h in (1, 3)],
        "copy": [result["copy"][h]["hits_at_1"] for h in (1, 3)],
        "diag": {k: diag[k] for k in ("slot_gap_next", "tokens_distinct", "mask_entropy")},
    }
    print(json.dumps(line), flush=True)
