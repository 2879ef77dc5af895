from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.config import TokenizerConfig
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.training.heads import encode_transitions, fit_heads, head_errors


def _model(action_size: int = 4):
    cfg = COMPASConfig.tiny()
    cfg.dynamics = dataclasses.replace(cfg.dynamics, kind="slots")
    return make_compas_world_model(cfg, OneHot(action_size))


SHIFT = torch.randn(4, 1, 16, generator=torch.Generator().manual_seed(123))


def _known_transitions(n: int = 2048, seed: int = 0) -> TensorDict:
    """Next slots = slots + a fixed shift per action; reward = a feature of the marked slot 0
    (the head normalises each slot, so the feature is read after LayerNorm)."""
    g = torch.Generator().manual_seed(seed)
    slots = torch.randn(n, 3, 16, generator=g)
    slots[:, 0, 15] += 6.0  # marks the rewarding slot
    a = torch.randint(0, 4, (n,), generator=g)
    nxt = slots + SHIFT[a]
    reward = torch.nn.functional.layer_norm(nxt, (16,))[:, 0, 0:1]
    return TensorDict({"slots": slots, "next_slots": nxt, "action": torch.eye(4)[a], "reward": reward},
                      batch_size=[n])  # fmt: skip


def test_fitting_the_heads_learns_a_known_reward_and_dynamics_and_nothing_else():
    torch.manual_seed(0)
    wm = _model()
    heads = {id(p) for m in (wm.reward_model, wm.slot_dynamics) for p in m.parameters()}
    frozen = {n: p.detach().clone() for n, p in wm.named_parameters() if id(p) not in heads}
    assert frozen and len(frozen) < len(list(wm.parameters()))
    fit, held = _known_transitions(seed=0), _known_transitions(512, seed=1)
    before = head_errors(wm, held)
    assert before["dynamics_vs_copy"] == pytest.approx(1.0, abs=1e-4)  # the head starts as the copy
    fit_heads(wm, fit, steps=800, batch_size=128, lr=3e-3)
    after = head_errors(wm, held)
    assert after["reward_r2"] > 0.9 > before["reward_r2"]
    assert after["dynamics_vs_copy"] < 0.2
    for n, p in wm.named_parameters():  # the representation is untouched
        if n in frozen:
            assert torch.equal(p, frozen[n]), n
    with pytest.raises(ValueError, match="steps must be >= 1"):
        fit_heads(wm, fit, steps=0)


def test_encoded_transitions_pair_each_frame_with_the_next(tmp_path):
    path = collect_dataset("shapes", tmp_path / "s", episodes=3, steps=5, seed=0, image_size=20, progress=False)
    ds = load_dataset(path)
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=20, vocab_size=32, hidden=16)
    cfg.dynamics = dataclasses.replace(cfg.dynamics, kind="slots")
    wm = make_compas_world_model(cfg, OneHot(20)).eval()
    tr = encode_transitions(wm, ds, episodes_per_batch=2)
    assert tr.shape == (3 * 4,)  # 4 transitions per 5-step episode
    eps = ds.episodes()
    # transition 5 is episode 1, step 1 -> 2; its next slots start slot attention from its slots
    with torch.no_grad():
        tokens = wm.tokenizer.encode(eps["pixels"][1, 2][None])
        nxt = wm.slot_encoder.encode(tokens, slots=tr["slots"][5][None])[0][0]
    assert torch.allclose(tr["next_slots"][5], nxt, atol=1e-5)
    assert torch.equal(tr["action"][5], eps["action"][1, 1].float())
    assert torch.equal(tr["reward"][5], eps["next", "reward"][1, 1].float())
