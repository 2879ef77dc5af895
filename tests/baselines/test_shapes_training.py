"""A tiny C-SWM learns 2D Shapes in about 20 s of CPU training."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import OneHot

from torchrl_compas.baselines import CSWMConfig, CSWMLoss, make_cswm_world_model
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.io.checkpoint import rng_state, set_rng_state
from torchrl_compas.metrics import evaluate


@pytest.fixture(scope="module")
def shapes_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("shapes")
    for split, episodes, seed in (("train", 100, 0), ("eval", 40, 1)):
        collect_dataset(
            "shapes", root / split, episodes=episodes, steps=20, seed=seed, image_size=20, workers=1, progress=False
        )
    train = load_dataset(root / "train", horizon=1, batch_size=256, env="shapes")
    return train, load_dataset(root / "eval", env="shapes")


def _learned(wm, val, loss, first):
    """What the test asserts of the model, by name: the loss fell five-fold, 1-step HITS@1 above 0.9
    on the 40-episode pool, and on the eval transitions where an object moved the transition's
    predictions are closer to the encoded next frame than the current frame is (by half)."""
    was_training, rng = wm.training, rng_state()
    try:
        result = evaluate(wm, val, horizons=[1, 5], pool_size=40, ties="pessimistic", seed=0)
        wm.eval()
        ep = val.episodes()
        px, nxt, act = (
            ep["pixels"][:, :-1].flatten(0, 1),
            ep["pixels"][:, 1:].flatten(0, 1),
            ep["action"][:, :-1].flatten(0, 1),
        )
        moved = (px != nxt).flatten(1).any(1)
        with torch.no_grad():
            z, z_next = wm.encode_pixels(px[moved])[1], wm.encode_pixels(nxt[moved])[1]
            pred = wm.transition.step(z, act[moved].float())
        err_model = (pred - z_next).pow(2).sum((1, 2)).mean()
        err_copy = (z - z_next).pow(2).sum((1, 2)).mean()
    finally:
        wm.train(was_training)
        set_rng_state(rng)
    met = {
        "loss_fell": loss < 0.2 * first,
        "hits_at_1": result["model"][1]["hits_at_1"] > 0.9,
        "no_pixel_metrics": "mse" not in result["model"][1],  # no decoder, no pixel metrics
        "enough_moves": int(moved.sum()) > 100,
        "transition_beats_copy": bool(err_model < 0.5 * err_copy),
    }
    return met, (result["model"][1]["hits_at_1"], float(err_model), float(err_copy))


@pytest.mark.slow
def test_tiny_cswm_learns_shapes(shapes_data, record_property):
    """Looked at every 500 steps, it stops at the first look where everything holds (2000 steps at
    most; looking draws nothing from the training's random state)."""
    train, val = shapes_data
    torch.manual_seed(0)
    wm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
    loss_fn = CSWMLoss(wm)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=1e-3)
    first = None
    for step in range(1, 2001):
        out = loss_fn(train.sample_transitions().reshape(-1))
        loss = out["loss_transition"] + out["loss_negative"]
        first = first if first is not None else loss.item()
        optim.zero_grad()
        loss.backward()
        optim.step()
        if step % 500 == 0:
            met, figures = _learned(wm, val, loss.item(), first)
            if all(met.values()):
                break
    record_property("stopped_at", step)  # `pytest --junitxml=FILE` keeps it
    record_property("hits_at_1_err_model_err_copy", figures)
    assert all(met.values()), (step, met, figures)
