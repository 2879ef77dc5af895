"""The trained models shipped in ``models/`` load and still predict: a regression guard for
exporting, loading and evaluation. Each is ranked on episodes collected afresh (other seeds than
its own eval split) and must beat the copy baseline of its own encoder, honest protocol."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_compas import COMPASWorldModel
from torchrl_compas.baselines import CSWMWorldModel
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.metrics import evaluate
from torchrl_compas.pretrained import load_pretrained

MODELS = Path(__file__).resolve().parents[1] / "models"


@torch.no_grad()
def _ranked(world_model, env: str, size: int, tmp_path, horizons: list[int], steps: int = 12) -> dict:
    split = collect_dataset(env, tmp_path / env, episodes=60, steps=steps, seed=1234, image_size=size, progress=False)
    dataset = load_dataset(split, env=env)
    return evaluate(world_model, dataset, horizons=horizons, pool_size=None, ties="pessimistic", seed=0)


def test_the_shipped_shapes_compas_beats_copy_on_fresh_episodes(tmp_path):
    world_model = load_pretrained(MODELS / "shapes-compas", expect=COMPASWorldModel)
    result = _ranked(world_model, "shapes", world_model.config.tokenizer.image_size, tmp_path, [1, 10])
    model, copy = result["model"][10]["hits_at_1"], result["copy"][10]["hits_at_1"]
    assert model >= copy + 0.1, (model, copy)  # trained: 0.96 against copy 0.67 (pool 200)
    assert result["model"][1]["hits_at_1"] >= 0.9


def test_the_shipped_pong_cswm_beats_copy_on_fresh_episodes(tmp_path):
    pytest.importorskip("ale_py")
    world_model = load_pretrained(MODELS / "pong-cswm", expect=CSWMWorldModel)
    # start steps over 40-step episodes: a Pong episode's first frames have no ball in play yet
    result = _ranked(world_model, "pong", world_model.config.image_size, tmp_path, [1, 5], steps=40)
    for h in (1, 5):
        model, copy = result["model"][h]["hits_at_1"], result["copy"][h]["hits_at_1"]
        assert model >= copy + 0.1, (h, model, copy)
