from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot

from torchrl_compas.baselines import CSWMConfig, CSWMTransition, make_cswm_world_model


def _z(b=4, k=5, d=2, seed=0):
    return torch.randn(b, k, d, generator=torch.Generator().manual_seed(seed))


def test_soft_attention_weights_sum_to_one_and_scale_the_action():
    net = CSWMTransition(CSWMConfig.tiny(action_attention="soft"), action_dim=20)
    z, a = _z(), torch.eye(20)[:4]
    w, value = net.attention(z, a)
    torch.testing.assert_close(w.sum(-1), torch.ones(4))
    assert (w > 0).all()
    torch.testing.assert_close(net.object_actions(z, a), w.unsqueeze(-1) * value.unsqueeze(1))


def test_hard_attention_sends_the_action_to_the_argmax_object_at_test_time():
    net = CSWMTransition(CSWMConfig.tiny(action_attention="hard"), action_dim=20)
    with torch.no_grad():
        net.attention.key.weight.mul_(20)  # sharper, distinct weights per sample
    z, a = _z(b=8), torch.eye(20)[:8]
    w, value = net.attention(z, a)
    acts = net.object_actions(z, a)  # [B, K, A]
    winner = w.argmax(-1)
    for i in range(8):
        torch.testing.assert_close(acts[i, winner[i]], value[i])
        others = torch.arange(5) != winner[i]
        assert acts[i, others].abs().sum() == 0
    assert len(set(winner.tolist())) > 1  # not a constant choice
    # hard_assignments entry i is the prediction when object i receives the action
    nxt, weights = net.hard_assignments(z, a)
    torch.testing.assert_close(weights, w)
    pick = nxt[torch.arange(8), winner]
    torch.testing.assert_close(pick, net(z, a))


def test_per_object_binding_reads_object_x_direction():
    net = CSWMTransition(CSWMConfig.tiny(), action_dim=20)
    a = torch.zeros(1, 20)
    a[0, 2 * 4 + 3] = 1.0  # object 2, direction 3
    acts = net.object_actions(_z(b=1), a)
    expected = torch.zeros(1, 5, 4)
    expected[0, 2, 3] = 1.0
    assert torch.equal(acts, expected)


def test_copy_binding_gives_every_object_the_action():
    net = CSWMTransition(CSWMConfig.pong(hidden_dim=32, num_objects=3), action_dim=6)
    a = torch.eye(6)[[1, 4]]
    assert torch.equal(net.object_actions(_z(b=2, k=3, d=4), a), a.unsqueeze(1).expand(2, 3, 6))


def test_per_object_binding_needs_a_multiple_of_the_objects():
    with pytest.raises(ValueError, match=r"action size 6 is not a multiple of num_objects=5"):
        CSWMTransition(CSWMConfig.tiny(), action_dim=6)


def test_gnn_is_permutation_equivariant():
    net = CSWMTransition(CSWMConfig.pong(hidden_dim=32, num_objects=4), action_dim=6).eval()
    z, a = _z(b=3, k=4, d=4), torch.eye(6)[:3]
    perm = torch.tensor([2, 0, 3, 1])
    torch.testing.assert_close(net(z[:, perm], a), net(z, a)[:, perm])


@pytest.mark.parametrize("attention", ["none", "soft", "hard"])
@pytest.mark.parametrize("discrete", [True, False])
def test_world_model_discrete_and_continuous(attention, discrete):
    binding = "per_object" if discrete else "copy"
    cfg = CSWMConfig.tiny(action_attention=attention, action_binding=binding)
    spec = OneHot(20) if discrete else Bounded(-1.0, 1.0, shape=(9,))
    wm = make_cswm_world_model(cfg, spec)
    a = spec.rand((2, 3)).float()
    td = TensorDict(pixels=torch.randint(0, 256, (2, 3, 20, 20), dtype=torch.uint8), batch_size=[2])
    out = wm.rollout(td, a)
    assert out["slots"].shape == (2, 3, 5, 2) and out["reward"].shape == (2, 3, 1)
    # step j of the rollout is the transition applied j times
    z = wm.encode_pixels(td["pixels"])[1]
    for j in range(3):
        z = wm.transition.step(z, a[:, j])
    torch.testing.assert_close(out["slots"][:, -1], z)
    with pytest.raises(ValueError, match=r"action must have shape \[2, " + str(spec.shape[-1])):
        wm.transition.step(z, torch.zeros(2, 7))
