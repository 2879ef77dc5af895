from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.config import TokenizerConfig
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.training.heads import (
    encode_episodes,
    encode_transitions,
    episode_transitions,
    fit_heads,
    fit_heads_rollout,
    head_errors,
    rollout_errors,
)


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


def test_a_fit_whose_loss_turns_non_finite_stops_before_the_step():
    """As training does: a NaN reward target (or a diverging rate) stops the fit with the step,
    and the heads keep the last finite weights."""
    wm = _model()
    bad = _known_transitions(64)
    bad["reward"][3] = float("nan")
    before = {n: p.detach().clone() for n, p in wm.reward_model.named_parameters()}
    with pytest.raises(FloatingPointError, match=r"the heads' loss is nan at fitting step 0"):
        fit_heads(wm, bad, steps=5, batch_size=64, lr=1e-3)
    for n, p in wm.reward_model.named_parameters():
        assert torch.equal(p, before[n]), n


def _shapes_episodes_and_model(tmp_path):
    """3 Shapes episodes of 5 steps at 20 px, and a tiny slot-head model that reads them."""
    path = collect_dataset("shapes", tmp_path / "s", episodes=3, steps=5, seed=0, image_size=20, progress=False)
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=20, vocab_size=32, hidden=16)
    cfg.dynamics = dataclasses.replace(cfg.dynamics, kind="slots")
    return load_dataset(path), make_compas_world_model(cfg, OneHot(20)).eval()


def test_encoded_transitions_pair_each_frame_with_the_next(tmp_path):
    ds, wm = _shapes_episodes_and_model(tmp_path)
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


def _known_episodes(e: int = 256, t: int = 8, seed: int = 0) -> TensorDict:
    """Episodes of the known world above: each step adds the action's shift to every slot; the
    reward of a step is the feature of the marked slot 0 in the frame it leads to."""
    g = torch.Generator().manual_seed(seed)
    slots = torch.randn(e, 3, 16, generator=g)
    slots[:, 0, 15] += 6.0
    a = torch.randint(0, 4, (e, t - 1), generator=g)
    frames = [slots]
    for i in range(t - 1):
        frames.append(frames[-1] + SHIFT[a[:, i]])
    s = torch.stack(frames, 1)
    reward = torch.nn.functional.layer_norm(s[:, 1:], (16,))[:, :, 0, 0:1]
    return TensorDict({"slots": s, "action": torch.eye(4)[a], "reward": reward}, batch_size=[e])


def test_rollout_fitting_learns_known_multi_step_dynamics_and_reward_and_nothing_else():
    torch.manual_seed(0)
    wm = _model()
    heads = {id(p) for m in (wm.reward_model, wm.slot_dynamics) for p in m.parameters()}
    frozen = {n: p.detach().clone() for n, p in wm.named_parameters() if id(p) not in heads}
    fit, held = _known_episodes(seed=0), _known_episodes(64, seed=1)
    before = rollout_errors(wm, held, (1, 3, 5), windows=512)
    for h in ("1", "3", "5"):  # the head starts as the copy transition
        assert before[h]["slots_vs_copy"] == pytest.approx(1.0, abs=1e-4)
    fit_heads_rollout(wm, fit, horizon=3, steps=600, batch_size=64, lr=3e-3)
    after = rollout_errors(wm, held, (1, 3, 5), windows=512)
    for h in ("1", "3", "5"):  # 5 steps: longer than the fitted rollouts, still followed
        assert after[h]["slots_vs_copy"] < 0.15, (h, after[h])
        assert after[h]["reward_r2"] > 0.8 > before[h]["reward_r2"], (h, after[h])
        assert after[h]["reward_r2_encoded"] > 0.8
        # the copy predicts no change of the reward (R^2 about 0 or below); the fitted rollout predicts it
        assert before[h]["reward_change_r2"] < 0.01 and after[h]["reward_change_r2"] > 0.5, (h, after[h])
    for n, p in wm.named_parameters():
        if n in frozen:
            assert torch.equal(p, frozen[n]), n


def test_the_reward_on_imagined_slots_trains_the_slot_head_too():
    """The rollout loss's reward term reaches the slot-space head: with targets equal to the
    copy transition's rollout (where the head starts), the slot term has no gradient, yet one
    step moves the head's output layer."""
    torch.manual_seed(0)
    wm = _model()
    eps = _known_episodes(64, t=4)
    with torch.no_grad():  # targets: the copy transition's own rollout, so the slot loss is 0 at the start
        eps["slots"] = eps["slots"][:, :1].expand(-1, 4, -1, -1).clone()
    start = {n: p.detach().clone() for n, p in wm.slot_dynamics.named_parameters()}
    losses = fit_heads_rollout(wm, eps, horizon=3, steps=1, batch_size=16, lr=1e-3)
    assert losses["slots"] == 0.0
    assert set(losses) == {"slots", "reward_imagined", "reward_encoded"}
    moved = [n for n, p in wm.slot_dynamics.named_parameters() if not torch.equal(p, start[n])]
    assert moved and any("out" in n for n in moved)


def test_rollout_fitting_refuses_bad_horizons_and_models_without_a_slot_head():
    wm = _model()
    eps = _known_episodes(8, t=4)
    for bad in (0, 4, 2.0):
        with pytest.raises(ValueError, match="horizon"):
            fit_heads_rollout(wm, eps, horizon=bad, steps=1)
    with pytest.raises(ValueError, match="steps must be >= 1"):
        fit_heads_rollout(wm, eps, horizon=1, steps=0)
    cfg = COMPASConfig.tiny()  # token dynamics: no slot-space head
    tokens_only = make_compas_world_model(cfg, OneHot(4))
    with pytest.raises(ValueError, match="slot-space head"):
        fit_heads_rollout(tokens_only, eps, horizon=1, steps=1)
    with pytest.raises(ValueError, match="slot-space head"):
        rollout_errors(tokens_only, eps)


def test_encoded_episodes_chain_slot_attention_and_give_the_transitions(tmp_path):
    ds, wm = _shapes_episodes_and_model(tmp_path)
    ep = encode_episodes(wm, ds, episodes_per_batch=2)
    assert ep.shape == (3,) and ep["slots"].shape == (3, 5, 3, 16) and ep["action"].shape == (3, 4, 20)
    raw = ds.episodes()
    with torch.no_grad():  # frame 3 of episode 1: slot attention started at frame 2's slots
        tokens = wm.tokenizer.encode(raw["pixels"][1, 3][None])
        nxt = wm.slot_encoder.encode(tokens, slots=ep["slots"][1, 2][None])[0][0]
    assert torch.allclose(ep["slots"][1, 3], nxt, atol=1e-5)
    assert torch.equal(ep["action"][1, 2], raw["action"][1, 2].float())
    assert torch.equal(ep["reward"][1, 2], raw["next", "reward"][1, 2].float())
    tr = episode_transitions(ep)
    assert tr.shape == (12,)  # transition 6 is episode 1, step 2 -> 3
    assert torch.equal(tr["slots"][6], ep["slots"][1, 2]) and torch.equal(tr["next_slots"][6], ep["slots"][1, 3])
    assert torch.equal(tr["reward"][6], ep["reward"][1, 2])
