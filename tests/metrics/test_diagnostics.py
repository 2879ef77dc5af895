from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.metrics.diagnostics import (
    THRESHOLDS,
    _usage,
    collapse_warnings,
    diagnose,
    foreground_patches,
)


def test_foreground_patches_against_the_mode_colour():
    px = torch.full((2, 3, 8, 8), 90, dtype=torch.uint8)  # a grey background, not black
    px[0, :, 0, 0] = 200  # patch 0 of frame 0
    px[1, 1, 7, 7] = 120  # 30/255 > 0.1 in one channel: patch 3 of frame 1
    px[1, 2, 4, 0] = 100  # 10/255 < 0.1: not foreground
    assert foreground_patches(px, 4).tolist() == [[True, False, False, False], [False, False, False, True]]


def test_usage_known_answers():
    assert _usage(torch.tensor([3, 3, 3, 3]), 8) == (1, pytest.approx(1.0))
    distinct, perplexity = _usage(torch.tensor([0, 1, 2, 3]), 8)
    assert distinct == 4 and perplexity == pytest.approx(4.0)


class _Batches:
    """A stand-in dataset: ``sample_transitions`` draws from a fixed set with the global RNG."""

    def __init__(self, td: TensorDict, batch_size: int):
        self.td, self.batch_size = td, batch_size

    def sample_transitions(self) -> TensorDict:
        return self.td[torch.randint(0, self.td.shape[0], (self.batch_size,))].unsqueeze(1)


def _shapes_like_batch(n=32, size=16, seed=0):
    """Black frames with one coloured 4x4 patch each; the action names the patch of frame t+1."""
    g = torch.Generator().manual_seed(seed)
    px = torch.zeros(n, 3, size, size, dtype=torch.uint8)
    nxt = torch.zeros_like(px)
    cells = (size // 4) ** 2
    a = torch.randint(0, cells, (n,), generator=g)
    b = torch.randint(0, cells, (n,), generator=g)
    for i in range(n):
        for frame, c in ((px, a[i]), (nxt, b[i])):
            r, q = divmod(int(c), size // 4)
            frame[i, 0, 4 * r : 4 * r + 4, 4 * q : 4 * q + 4] = 255
    action = torch.nn.functional.one_hot(b, cells).float()
    return TensorDict({"pixels": px, "action": action, ("next", "pixels"): nxt}, batch_size=[n])


def test_diagnose_reports_every_figure_and_restores_state():
    torch.manual_seed(0)
    cfg = COMPASConfig.tiny()
    wm = make_compas_world_model(cfg, 16).train()
    ds = _Batches(_shapes_like_batch(), batch_size=8)
    rng = torch.get_rng_state()
    d = diagnose(wm, ds, batch_size=8, batches=2)
    assert torch.equal(torch.get_rng_state(), rng) and wm.training
    for key in ("tokens_distinct", "fg_non_background_share", "fg_fill_mse", "accuracy_object", "slot_gap_next",
                "object_recall", "mask_entropy", "slot_distance_rel"):  # fmt: skip
        assert math.isfinite(d[key]), key
    assert "changed_recall" in d  # NaN when no token changes (an untrained dVAE: one token)
    assert 0.0 <= d["mask_entropy"] <= 1.0 + 1e-6
    again = diagnose(wm, ds, batch_size=8, batches=2)  # seeded: the same numbers twice
    assert all(again[k] == d[k] or (again[k] != again[k] and d[k] != d[k]) for k in d)


def test_slot_gap_is_zero_for_a_decoder_without_cross_attention():
    """A decoder whose cross-attention outputs are zeroed cannot read the slots: gap exactly 0."""
    torch.manual_seed(0)
    wm = make_compas_world_model(COMPASConfig.tiny(), 16)
    with torch.no_grad():
        for block in wm.transformer.transformer.blocks:
            block.cross_attn.proj.weight.zero_()
            block.cross_attn.proj.bias.zero_()
    d = diagnose(wm, _Batches(_shapes_like_batch(), 8), batch_size=8, generate=False)
    assert d["slot_gap_next"] == pytest.approx(0.0, abs=1e-6)
    assert any("ignores the slots" in w for w in collapse_warnings(d))


def test_collapse_warnings_name_each_failure():
    healthy = {"tokens_distinct": 6, "fg_non_background_share": 1.0, "slot_gap_next": 0.5, "mask_entropy": 0.3,
               "slot_distance_rel": 0.8, "object_recall": 0.9, "copy_object_recall": 0.8}  # fmt: skip
    assert collapse_warnings(healthy) == []
    assert collapse_warnings({**healthy, "fg_reconstruction_mse": 0.001, "fg_fill_mse": 0.3}) == []
    lost = collapse_warnings({**healthy, "fg_reconstruction_mse": 0.29, "fg_fill_mse": 0.3})
    assert len(lost) == 1 and "objects are lost" in lost[0]
    cases = {
        "tokens_distinct": (1, "dVAE codebook collapse"),
        "fg_non_background_share": (0.0, "dVAE codebook collapse"),
        "slot_gap_next": (0.0, "ignores the slots"),
        "mask_entropy": (0.999, "slot masks are uniform"),
        "slot_distance_rel": (0.0, "collapsed onto each other"),
        "object_recall": (0.1, "misses the objects"),
    }
    for key, (value, words) in cases.items():
        found = collapse_warnings({**healthy, key: value})
        assert len(found) == 1 and words in found[0], key
    assert set(THRESHOLDS) <= set(healthy)


def test_diagnose_draws_the_same_transitions_whatever_the_loaders_batch_size(tmp_path):
    """Training validates with its loader's batch size and evaluate.py with another: both report
    the same diagnostics for one checkpoint."""
    torch.manual_seed(0)
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = dataclasses.replace(cfg.tokenizer, image_size=20)
    wm = make_compas_world_model(cfg, OneHot(20))
    path = collect_dataset("shapes", tmp_path / "d", episodes=6, steps=10, image_size=20, seed=1, progress=False)
    small, large = (diagnose(wm, load_dataset(path, batch_size=b), batch_size=16) for b in (4, 64))
    assert all(small[k] == large[k] or (small[k] != small[k] and large[k] != large[k]) for k in small)
