"""A tiny C-SWM learns 2D Shapes in about 20 s of CPU training."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import OneHot

from torchrl_compas.baselines import CSWMConfig, CSWMLoss, make_cswm_world_model
from torchrl_compas.data import collect_dataset, load_dataset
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


@pytest.mark.slow
def test_tiny_cswm_learns_shapes(shapes_data):
    train, val = shapes_data
    torch.manual_seed(0)
    wm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
    loss_fn = CSWMLoss(wm)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=1e-3)
    first = None
    for _ in range(2000):
        out = loss_fn(train.sample_transitions().reshape(-1))
        loss = out["loss_transition"] + out["loss_negative"]
        first = first if first is not None else loss.item()
        optim.zero_grad()
        loss.backward()
        optim.step()
    assert loss.item() < 0.2 * first

    result = evaluate(wm, val, horizons=[1, 5], pool_size=40, ties="pessimistic", seed=0)
    assert result["model"][1]["hits_at_1"] > 0.9
    assert "mse" not in result["model"][1]  # no decoder, no pixel metrics

    # the transition has learned the dynamics: predictions are closer to the encoded next frame
    # than the current frame is, on the eval transitions where an object moved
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
    assert moved.sum() > 100
    err_model = (pred - z_next).pow(2).sum((1, 2)).mean()
    err_copy = (z - z_next).pow(2).sum((1, 2)).mean()
    assert err_model < 0.5 * err_copy
