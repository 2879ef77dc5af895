from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASKeys
from torchrl_compas.baselines import CSWMConfig, CSWMLoss, energy, hinge_loss, make_cswm_world_model


def test_energy_hand_values():
    z = torch.tensor([[[0.0, 0.0], [1.0, 1.0]]])
    target = torch.tensor([[[1.0, 0.0], [1.0, 3.0]]])
    # squared distances 1 and 4, mean over objects 2.5, times 0.5 / 0.5^2 = 2
    assert energy(z, target, sigma=0.5).item() == pytest.approx(5.0)
    assert energy(z, target, sigma=1.0).item() == pytest.approx(1.25)


def test_hinge_loss_hand_values():
    positive = torch.tensor([5.0, 1.0])
    negative = torch.tensor([0.25, 2.0])
    # mean positive 3; hinge terms max(0, 1 - 0.25) = 0.75 and max(0, 1 - 2) = 0 -> 0.375
    assert hinge_loss(positive, negative, hinge=1.0).item() == pytest.approx(3.375)
    assert hinge_loss(positive, negative, hinge=3.0).item() == pytest.approx(3.0 + (2.75 + 1.0) / 2)


def _batch(cfg, b=6, a=20, seed=0):
    g = torch.Generator().manual_seed(seed)
    s = cfg.image_size
    return TensorDict(
        {
            "pixels": torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8, generator=g),
            "action": torch.eye(a)[torch.randint(0, a, (b,), generator=g)],
            ("next", "pixels"): torch.randint(0, 256, (b, 3, s, s), dtype=torch.uint8, generator=g),
        },
        batch_size=[b],
    )


@pytest.mark.parametrize("attention", ["none", "soft", "hard"])
def test_loss_is_the_cswm_formula(attention):
    cfg = CSWMConfig.tiny(action_attention=attention)
    wm = make_cswm_world_model(cfg, OneHot(20)).eval()
    loss_fn = CSWMLoss(wm)
    td = _batch(cfg)
    torch.manual_seed(3)
    out = loss_fn(td)
    torch.manual_seed(3)
    perm = torch.randperm(6)
    z = wm.encoder.encode(td["pixels"])[0]
    z_next = wm.encoder.encode(td["next", "pixels"])[0]
    net = wm.dynamics
    if attention == "hard":
        # expectation over which object receives the (projected) action
        w, value = net.attention(z, td["action"])
        expected = torch.zeros(6)
        for i in range(cfg.num_objects):
            acts = torch.zeros(6, cfg.num_objects, 20)
            acts[:, i] = value
            expected += w[:, i] * energy(z + net.gnn(z, acts), z_next, 0.5)
        positive = expected
    else:
        positive = energy(net(z, td["action"]), z_next, 0.5)
    negative = energy(z[perm], z_next, 0.5)
    torch.testing.assert_close(out["loss_transition"], positive.mean())
    torch.testing.assert_close(out["loss_negative"], (1.0 - negative).clamp_min(0).mean())


@pytest.mark.parametrize("attention", ["none", "soft", "hard"])
def test_gradients_reach_every_trained_part(attention):
    cfg = CSWMConfig.tiny(action_attention=attention)
    wm = make_cswm_world_model(cfg, OneHot(20))
    out = CSWMLoss(wm)(_batch(cfg))
    (out["loss_transition"] + out["loss_negative"]).backward()
    parts = {"encoder": wm.encoder, "gnn": wm.dynamics.gnn}
    if attention != "none":
        parts["attention"] = wm.dynamics.attention
    for name, module in parts.items():
        grads = [p.grad for p in module.parameters() if p.grad is not None]
        assert grads and sum(g.abs().sum() for g in grads) > 0, name
    # the reward head is not part of the C-SWM loss
    assert all(p.grad is None for p in wm.reward_model.parameters())


def test_missing_key_and_set_keys():
    cfg = CSWMConfig.tiny()
    loss_fn = CSWMLoss(make_cswm_world_model(cfg, OneHot(20), keys=COMPASKeys(pixels="obs")))
    td = _batch(cfg)
    with pytest.raises(KeyError, match=r"Missing key .+obs.+ \(frame t"):
        loss_fn(td)
    renamed = td.clone()
    renamed.rename_key_("pixels", "obs")
    renamed.rename_key_(("next", "pixels"), ("next", "obs"))
    assert torch.isfinite(loss_fn(renamed)["loss_transition"])
    other = CSWMLoss(make_cswm_world_model(cfg, OneHot(20)))
    other.set_keys(pixels="obs")
    assert torch.isfinite(other(renamed)["loss_transition"])
    with pytest.raises(ValueError):
        other.set_keys(frames="obs")
