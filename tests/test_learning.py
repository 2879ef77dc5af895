"""COMPAS learns dynamics: a small model trained for a few minutes on 2D Shapes with two objects
beats the copy baseline at 3 steps under pessimistic ties on every held-out episode, keeps each
object in its own token and in a slot of its own, and has a decoder that depends on its slots
(issue 11, point 5).

The test looks at the model at ``learning_check.CHECKS`` (450 to 750 of the 850 steps) and at the
end, and stops at the first look where every criterion holds (``learning_check.criteria``): the
claim is that the 850-step schedule meets them by its end at the latest. Looking restores every
random state, so the steps up to a stop are those of an unobserved run. Seed 0 stops at the first
look, 450 steps: 3-step HITS@1 0.35 against copy 0.15 (at 850: 0.63 against 0.18). Seeds 1-4
first pass at 550, 450, 450 and 450 and pass at every later look (today's code,
``results/learning-test/seeds-farthest-k4-850-looks.jsonl``; the table below is from 2026-12-20).

Two objects, because with five the copy baseline is too strong for a few minutes' training: there
(850 steps, 95 s on the 2-core machine) HITS@1 was 0.93 / 0.60 at 1 / 3 steps against copy's
0.92 / 0.73; the main job beats copy at 5 and 10 steps with five (README, "Results"). The main
job's slot attention: fixed keys of the token ids, farthest-point starting slots, K = 4 (the two
objects, the background and a spare that splits the background).

HITS@1 at 1 / 3 steps, model against copy, fp32, 1 thread beside another run on the 2-vCPU AMD
EPYC (``results/learning-test/``), with the former slot attention (learned keys with positions,
Gaussian starting slots) and with this test's:

| seed | former, K = 5, 1700 steps | this test: farthest, K = 4, 850 steps |
|---|---|---|
| 0 | 0.75 / 0.62 vs 0.35 / 0.15 | 0.78 / 0.57 vs 0.39 / 0.18 |
| 1 | 0.78 / 0.59 vs 0.33 / 0.14 | 0.71 / 0.58 vs 0.38 / 0.18 |
| 2 | 0.75 / 0.71 vs 0.37 / 0.16 | 0.80 / 0.58 vs 0.38 / 0.16 |
| 3 | 0.75 / 0.61 vs 0.35 / 0.15 | 0.80 / 0.70 vs 0.34 / 0.18 |
| 4 | 0.84 / 0.65 vs 0.34 / 0.14 | 0.68 / 0.48 vs 0.35 / 0.16 |

With the former slot attention 850 steps were at the edge (K = 4: 3-step HITS@1 0.13 / 0.10
against copy 0.19 / 0.17 at seeds 0 and 1) and its slots bound the two objects in 71-99% of the
frames; with this one every object has a slot of its own in every held-out start frame at every
seed. About 390-450 s per seed at one thread beside another run. ``experiments/seeds/learning_seeds.py``
reruns the protocol at any seeds and slot settings; ``LEARNING_TEST_SEED`` picks the seed here
(``LEARNING_TEST_STEPS`` and ``LEARNING_TEST_WARM`` the schedule). Shorter schedules fail at some
seed (``results/learning-test/seeds-farthest-k4-*.jsonl``): 650 steps after the 400-step warm start
passed at seeds 0-3 (3-step HITS@1 0.52-0.62 against copy 0.16-0.19) and failed at seed 4 (0.21
against 0.19); a 250-step warm start left seed 1 predicting empty frames (0.00) at 450 and 700.
bf16 is opt-in (``LEARNING_TEST_BF16=1``): on a CPU without AVX512-BF16 or AMX oneDNN emulates it
and the training steps run 13x slower (``native_bf16``), which made one CI run take 46 minutes.
With the paper's settings where we differ (position std 0.02, no memory norm, no codebook term, no
dVAE warm start; K = 3, 850 steps) it gave 0.08 against 0.19 (bf16, Xeon)."""

from __future__ import annotations

import os
import time

import pytest

from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.diagnostics import diagnose
from torchrl_compas.training import learning_check
from torchrl_compas.training.learning_check import criteria, train_small_compas, two_object_splits

BF16 = os.environ.get("LEARNING_TEST_BF16", "0") == "1"  # fp32 unless asked: the same numbers on every CPU
STEPS = int(os.environ.get("LEARNING_TEST_STEPS", learning_check.STEPS))  # after the dVAE warm start
WARM = int(os.environ.get("LEARNING_TEST_WARM", learning_check.WARM))  # dVAE warm-start steps
SEED = int(os.environ.get("LEARNING_TEST_SEED", "0"))  # other seeds: see the module docstring


@pytest.mark.slow
def test_small_compas_beats_the_copy_baseline_at_three_steps(tmp_path, record_property):
    t0 = time.perf_counter()
    train, held_out = two_object_splits(tmp_path)
    looks = []  # (step, result, diagnostics, criteria) at each look

    def passes(wm, step):
        result = evaluate(wm, held_out, horizons=[1, 3], seed=0)  # every episode, pessimistic ties
        diag = diagnose(wm, held_out)
        looks.append((step, result, diag, criteria(result, diag)))
        return all(looks[-1][3].values())

    train_small_compas(train, STEPS, seed=SEED, warm=WARM, bf16=BF16, until=passes)
    step, result, diag, met = looks[-1]
    elapsed = time.perf_counter() - t0
    summary = {h: (result["model"][h]["hits_at_1"], result["copy"][h]["hits_at_1"]) for h in (1, 3)}
    # the figures of every seed, passing or not (`pytest --junitxml=FILE` keeps them)
    record_property("seed", SEED)
    record_property("looks", [(look[0], [k for k, v in look[3].items() if not v]) for look in looks])
    record_property("hits_at_1_model_copy", summary)
    record_property("binding", result.get("binding"))
    record_property("seconds", round(elapsed, 1))
    assert result["protocol"]["ties"] == "pessimistic" and result["protocol"]["pool_size"] == 100
    assert met["beats_copy_at_3"], (step, summary, diag, elapsed)  # by 0.1 HITS@1 at 3 steps
    assert met["beats_copy_at_1"], (step, summary, diag, elapsed)
    assert met["decoder_reads_slots"], (step, summary, diag)  # slot_gap_next > 0.5
    assert met["objects_have_tokens"], (step, summary, diag)  # background and two objects, not merged
    assert met["masks_not_uniform"], (step, summary, diag)
    assert met["one_slot_per_object"], result["binding"]  # FG-ARI and own-slot share above 0.9
