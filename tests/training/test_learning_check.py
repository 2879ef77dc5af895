"""The learning check's early stop: looking at the model does not change the run it looks at."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.training.learning_check import criteria, train_small_compas


@pytest.fixture(scope="module")
def train(tmp_path_factory):
    root = tmp_path_factory.mktemp("two") / "train"
    collect_dataset("shapes", root, episodes=4, steps=6, seed=0, image_size=20, progress=False,
                    env_kwargs={"num_objects": 2})  # fmt: skip
    return load_dataset(root, horizon=1, batch_size=4, env="shapes")


def _params(wm):
    return {k: v.clone() for k, v in wm.state_dict().items()}


def test_looks_restore_every_random_state_and_the_mode(train):
    plain = _params(train_small_compas(train, 3, warm=1, checks=(1, 2)))
    seen = []

    def meddle(wm, step):  # draws from every generator the run uses and flips the mode
        seen.append((step, wm.training))
        torch.rand(3), np.random.rand(3), random.random()
        wm.train()
        return False

    looked = train_small_compas(train, 3, warm=1, checks=(1, 2), until=meddle)
    assert seen == [(1, False), (2, False), (3, False)]  # each check, then the last step, in eval mode
    assert not looked.training
    for k, v in _params(looked).items():
        assert torch.equal(v, plain[k]), k


def test_the_first_true_stops_the_run(train):
    seen = []
    wm = train_small_compas(train, 3, warm=1, checks=(1, 2, 7), until=lambda wm, step: seen.append(step) or step == 2)
    assert seen == [1, 2] and not wm.training  # checks past the end are ignored; it stopped at 2
    full = _params(train_small_compas(train, 3, warm=1, checks=()))
    assert any(not torch.equal(v, full[k]) for k, v in _params(wm).items())


def test_criteria_name_each_way_to_fail():
    result = {"model": {1: {"hits_at_1": 0.8}, 3: {"hits_at_1": 0.5}},
              "copy": {1: {"hits_at_1": 0.4}, 3: {"hits_at_1": 0.45}},
              "binding": {"fg_ari": 0.95, "own_slot_share": 1.0}}  # fmt: skip
    diag = {"slot_gap_next": 1.0, "tokens_distinct": 3, "mask_entropy": 0.5}
    met = criteria(result, diag)
    assert [k for k, v in met.items() if not v] == ["beats_copy_at_3"]  # 0.05 above copy, not 0.1
    result["model"][3]["hits_at_1"] = 0.55
    assert all(criteria(result, diag).values())
    assert not criteria({**result, "binding": {}}, diag)["one_slot_per_object"]
