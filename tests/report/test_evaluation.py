from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.report import evaluation
from torchrl_compas.report.evaluation import episode_pictures


class _Episodes:
    """The part of a COMPASDataset that episode_pictures reads: one 8-step episode."""

    def __init__(self, env: str):
        self.env, self.steps = env, 8
        g = torch.Generator().manual_seed(0)
        pixels = torch.randint(0, 256, (8, 3, 16, 16), dtype=torch.uint8, generator=g)
        self._ep = TensorDict(pixels=pixels, action=torch.eye(6)[torch.arange(8) % 6], batch_size=[8])

    def episode(self, i: int) -> TensorDict:
        return self._ep


@pytest.mark.parametrize(("env", "start", "expected"), [("shapes", None, 0), ("pong", None, 1), ("pong", 0, 0)])
def test_pictures_skip_pong_s_reset_frame_unless_asked(env, start, expected):
    """Pong's reset observation (an olive frame) is unlike any later one: the pictured rollout
    starts one frame later there, unless a start is asked for."""
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6)).eval()
    data = _Episodes(env)
    pictures = episode_pictures(wm, data, steps=4, start=start)
    ep = data.episode(0)
    assert pictures["start_step"] == expected and torch.equal(pictures["start"], ep["pixels"][expected])
    assert torch.equal(pictures["real"], ep["pixels"][expected + 1 : expected + 5])
    assert torch.equal(pictures["actions"], ep["action"][expected : expected + 4])
    assert pictures["frame_steps"][0] == expected
    with pytest.raises(ValueError, match=r"start=7 must lie in \[0, 7\)"):
        episode_pictures(wm, data, start=7)


def test_a_report_that_cannot_be_written_leaves_no_half_folder(tmp_path, monkeypatch):
    result = {"model": {1: {"hits_at_1": 0.5, "mrr": 0.6}}, "copy": {1: {"hits_at_1": 0.2, "mrr": 0.3}},
              "protocol": {"pool_size": 2, "ties": "pessimistic"}}  # fmt: skip

    def full(path, text):
        raise OSError(f"Could not write {str(path)!r} (No space left on device). 0.0 MB are free on that disk.")

    monkeypatch.setattr(evaluation, "write_text", full)
    with pytest.raises(OSError, match=r"metrics\.json' .*MB are free"):
        evaluation.write_evaluation(tmp_path / "eval" / "pool2", result)
    assert not (tmp_path / "eval" / "pool2").exists()
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "notes.txt").write_text("mine")
    with pytest.raises(OSError):
        evaluation.write_evaluation(tmp_path / "kept", result)  # a folder it did not create stays
    assert (tmp_path / "kept" / "notes.txt").read_text() == "mine"
