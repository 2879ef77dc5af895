from __future__ import annotations

import contextlib
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, COMPASKeys, make_compas_world_model
from torchrl_compas.config import DynamicsConfig, TokenizerConfig
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.envs.shapes import COLORS, GRID, Shapes2DEnv
from torchrl_compas.metrics import draw_starts, evaluate
from torchrl_compas.metrics.evaluate import flat_distance_matrix
from torchrl_compas.protocol import SlotWorldModel
from torchrl_compas.report import aggregate, comparison_table, markdown_table, write_evaluation


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    path = collect_dataset(
        "shapes", tmp_path_factory.mktemp("ev") / "s", episodes=16, steps=20, seed=3, image_size=32, progress=False
    )
    return load_dataset(path)


class PerfectShapesModel:
    """A world model that knows 2D Shapes: slots are one-hot object cells read off the frame, the
    rollout applies the true dynamics. ``action_offset`` makes it read the wrong actions. It
    implements :class:`SlotWorldModel` without being an ``nn.Module``."""

    keys = COMPASKeys()
    action_size, discrete, config = 20, True, None
    has_decoder, has_slot_masks, predicts_tokens = True, False, True
    training = False

    def train(self, mode=True):
        self.training = mode
        return self

    def eval(self):
        return self.train(False)

    def fixed_slot_init(self, seed):
        return contextlib.nullcontext()

    def encode(self, td):
        td["tokens"], td["slots"] = self.encode_pixels(td["pixels"])
        return td

    def step(self, slots, action):
        return self.rollout(TensorDict(slots=slots, batch_size=slots.shape[:1]), action[:, None])[:, 0]

    def compile_networks(self, **kwargs):
        pass

    def __init__(self, action_offset: int = 0):
        self.env = Shapes2DEnv(32)
        self.action_offset = action_offset

    def positions(self, frames: torch.Tensor) -> torch.Tensor:
        c, o = self.env.cell, self.env.offset
        out = []
        for frame in frames:
            pos = []
            for colour in COLORS:
                ys, xs = torch.nonzero((frame == colour[:, None, None]).all(0), as_tuple=True)
                pos.append([(int(ys.float().mean()) - o) // c, (int(xs.float().mean()) - o) // c])
            out.append(pos)
        return torch.tensor(out)

    def slots(self, pos: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.one_hot(pos[..., 0] * GRID + pos[..., 1], GRID * GRID).float()

    def encode_pixels(self, pixels, generator=None):
        pos = self.positions(pixels)
        return pos.flatten(-2), self.slots(pos)

    def rollout(self, td, actions):
        pos = td["slots"].argmax(-1)
        pos = torch.stack([pos // GRID, pos % GRID], -1)
        steps = []
        h = actions.shape[1]
        for j in range(h):
            a = actions[:, min(j + self.action_offset, h - 1)].argmax(-1)
            pos = torch.stack([self.env.move(p, int(ai)) for p, ai in zip(pos, a, strict=True)])
            steps.append(TensorDict(slots=self.slots(pos), tokens=pos.flatten(-2), batch_size=[len(pos)]))
        return torch.stack(steps, 1)

    def decode(self, tokens):
        return torch.stack([self.env.render_positions(t.view(5, 2)) for t in tokens])


def test_a_perfect_model_ranks_first_and_beats_the_copy_baseline(shapes):
    r = evaluate(PerfectShapesModel(), shapes, horizons=(1, 5, 10), seed=0)
    for h in (1, 5, 10):
        assert r["model"][h]["hits_at_1"] == 1.0 and r["model"][h]["mrr"] == 1.0
        assert r["model"][h]["mse"] == 0.0 and r["model"][h]["psnr"] == pytest.approx(100.0)
        # a perfect model does not drift from the re-encoded real frames; copying does, more with h
        assert r["model"][h]["distance"] == pytest.approx(0.0, abs=1e-6) and r["copy"][h]["distance"] > 0
        # the copy baseline's PSNR is that of its mean MSE, however many frames it copies exactly
        assert r["copy"][h]["psnr"] == pytest.approx(10 * math.log10(1 / r["copy"][h]["mse"]), rel=1e-5)
    assert r["copy"][10]["hits_at_1"] < 1.0
    assert r["protocol"]["pool_size"] == 16 and r["protocol"]["ties"] == "pessimistic"
    assert max(r["protocol"]["start_steps"]) <= 20 - 1 - 10


def test_misaligned_actions_are_caught(shapes):
    r = evaluate(PerfectShapesModel(action_offset=1), shapes, horizons=(5, 10), seed=0)
    assert r["model"][10]["hits_at_1"] < 1.0


def test_same_seed_same_numbers_and_pools(shapes):
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=32, vocab_size=32, hidden=16)
    wm = make_compas_world_model(cfg, OneHot(20))
    a = evaluate(wm, shapes, horizons=(1, 3), seed=4, batch_size=5)
    assert evaluate(wm, shapes, horizons=(1, 3), seed=4, batch_size=5) == a  # the same seed: the same numbers
    b = evaluate(wm, shapes, horizons=(1, 3), seed=4, batch_size=7)
    # batching changes the numbers only by float rounding: the same pools and starts, the errors
    # and drift up to 1e-5, and the ranks up to a near-tie of this untrained model's slots (float
    # noise of a batch size's kernels, e.g. at one thread, can flip one rank in the pool of 16)
    assert a["protocol"] == b["protocol"]
    for m in ("model", "copy"):
        for h in (1, 3):
            ra, rb = a[m][h], b[m][h]
            for key in ("mse", "psnr", "distance"):
                assert ra[key] == pytest.approx(rb[key], rel=1e-5, abs=1e-8), (m, h, key)
            assert abs(ra["hits_at_1"] - rb["hits_at_1"]) <= 1 / 16 and abs(ra["mrr"] - rb["mrr"]) <= 1 / 32
    c = evaluate(wm, shapes, horizons=(1, 3), seed=5, pool_size=8)
    assert c["protocol"]["pool_size"] == 8 and c["protocol"]["start_steps"] != a["protocol"]["start_steps"][:8]
    with pytest.raises(ValueError, match=r"pool_size must be in \[1, 16\]"):
        evaluate(wm, shapes, pool_size=17)
    with pytest.raises(ValueError, match="does not fit in episodes of 20 steps"):
        draw_starts(4, 20, 20, 0)


def test_report_table_and_aggregation(shapes):

    r = evaluate(PerfectShapesModel(), shapes, horizons=(1, 5), seed=0)
    table = markdown_table(r, title="Shapes")
    assert "| COMPAS | 1.00 | 1.00 | 1.00 | 1.00 |" in table
    assert "| model | 1 step MRR | 1 step HITS@1 | 5 step MRR | 5 step HITS@1 |" in table
    assert "Pool 16 episodes, ties pessimistic" in table
    r2 = evaluate(PerfectShapesModel(action_offset=1), shapes, horizons=(1, 5), seed=0)
    agg = aggregate([r, r2])
    mean, std = agg["model"][5]["hits_at_1"]
    assert mean == pytest.approx((1.0 + r2["model"][5]["hits_at_1"]) / 2) and std > 0
    assert "± " in markdown_table(agg) and "mean ± std over 2 runs" in markdown_table(agg)


def test_fg_ari_on_trifinger_and_the_written_report(tmp_path):

    path = collect_dataset(
        "trifinger_push", tmp_path / "tf", episodes=3, steps=12, seed=0, image_size=32, progress=False
    )
    ds = load_dataset(path)
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=32, vocab_size=16, hidden=8)
    wm = make_compas_world_model(cfg, 9)
    r = evaluate(wm, ds, horizons=(1, 2), seed=0)
    assert -1.0 <= r["fg_ari"] <= 1.0
    paths = write_evaluation(tmp_path / "run", r, wm, ds, title="TriFinger")
    report = paths["report"].read_text()
    assert "FG-ARI" in report and "| copy baseline |" in report
    for key in ("metrics", "slot_masks", "rollout", "rollout_gif"):
        assert paths[key].exists(), key


class PerfectObjectModel(PerfectShapesModel):
    """The perfect model without a decoder, its objects in a fixed order (like C-SWM)."""

    has_decoder = predicts_tokens = False

    def decode(self, tokens):
        raise AssertionError("evaluate() decoded with a model whose has_decoder is False")


def test_the_test_models_implement_the_world_model_protocol():

    assert isinstance(PerfectShapesModel(), SlotWorldModel) and isinstance(PerfectObjectModel(), SlotWorldModel)


def test_flat_distance_and_models_without_a_decoder(shapes):

    t = torch.tensor([[[0.0, 0.0], [1.0, 1.0]], [[2.0, 0.0], [0.0, 0.0]]])
    p = torch.tensor([[[1.0, 1.0], [0.0, 0.0]], [[2.0, 0.0], [0.0, 2.0]]])
    # sum over objects of the squared difference averaged over the 2 dims, no matching
    expected = torch.tensor([[2.0, 3.0], [1.0, 2.0]])
    torch.testing.assert_close(flat_distance_matrix(t, p), expected)
    r = evaluate(PerfectObjectModel(), shapes, horizons=(1, 5), seed=0, distance="flat")
    assert r["model"][5]["hits_at_1"] == 1.0 and "mse" not in r["model"][5] and "psnr" not in r["copy"][1]
    assert r["protocol"]["distance_rule"] == "flat" and "C-SWM" in r["protocol"]["distance"]
    with pytest.raises(ValueError, match=r"distance must be one of \('hungarian', 'flat'\); got 'l1'"):
        evaluate(PerfectObjectModel(), shapes, distance="l1")


def test_comparison_table(shapes):

    good = evaluate(PerfectShapesModel(), shapes, horizons=(1, 5), seed=0)
    flat = evaluate(PerfectObjectModel(), shapes, horizons=(1, 5), seed=0, distance="flat")
    bad = evaluate(PerfectShapesModel(action_offset=1), shapes, horizons=(1, 5), seed=0)
    table = comparison_table({"COMPAS": aggregate([good, bad]), "C-SWM": flat}, title="Shapes")
    lines = table.splitlines()
    assert lines[2] == "| model | 1 step MRR | 1 step HITS@1 | 5 step MRR | 5 step HITS@1 |"
    assert any(line.startswith("| COMPAS | 0.") and line.count("±") == 4 for line in lines)
    assert "| C-SWM | 1.00 | 1.00 | 1.00 | 1.00 |" in lines
    assert sum(line.startswith("| copy baseline") for line in lines) == 2
    assert "Hungarian-matched slots for COMPAS, objects in their own order" in table
    assert "MSE" not in markdown_table(flat)  # no pixel table without a decoder
    with pytest.raises(ValueError, match="evaluated at horizons"):
        comparison_table({"a": good, "b": evaluate(PerfectShapesModel(), shapes, horizons=(1,), seed=0)}, "x")


def test_the_slot_space_head_is_evaluated_with_the_same_metrics(shapes):

    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=32, vocab_size=32, hidden=16)
    cfg.dynamics = DynamicsConfig(kind="slots", layers=1, heads=2, width=16)
    wm = make_compas_world_model(cfg, OneHot(20))
    slots = evaluate(wm, shapes, horizons=(1, 3), seed=0)
    assert set(slots["model"][3]) == {"hits_at_1", "mrr", "distance"}  # no predicted frames, no pixel errors
    tokens = evaluate(wm.with_dynamics("tokens"), shapes, horizons=(1, 3), seed=0)
    assert "mse" in tokens["model"][3]
    assert tokens["copy"][1]["mrr"] == slots["copy"][1]["mrr"]  # same encoder, same protocol


class PerfectMasksModel(PerfectShapesModel):
    """The perfect model on 20 px Shapes, with slot masks that give each object's token to its own
    slot and every background token to a sixth slot."""

    has_slot_masks = True

    def __init__(self):
        super().__init__()
        self.env = Shapes2DEnv(20)

    def encode(self, td):
        td = super().encode(td)
        pos = self.positions(td["pixels"])  # [B, 5, 2]
        owner = torch.full((len(pos), GRID * GRID), 5)
        owner.scatter_(1, pos[..., 0] * GRID + pos[..., 1], torch.arange(5).expand(len(pos), -1))
        td["slot_attention"] = torch.nn.functional.one_hot(owner, 6).transpose(1, 2).float()  # [B, 6, 25]
        return td


def test_binding_of_perfect_masks_and_of_data_without_labels(tmp_path):
    path = collect_dataset("shapes", tmp_path / "s20", episodes=6, steps=12, seed=0, image_size=20, progress=False)
    ds = load_dataset(path)
    r = evaluate(PerfectMasksModel(), ds, horizons=(1,), seed=0)
    b = r["binding"]
    assert b["frames"] == 6 and b["fg_ari"] == pytest.approx(1.0) and b["own_slot_share"] == 1.0
    names = {"red square", "green circle", "blue triangle", "yellow cross", "magenta diamond"}
    assert set(b["own_slot_by_object"]) == names and all(v == 1.0 for v in b["own_slot_by_object"].values())
    masks = Shapes2DEnv(20)._masks  # each object's shape inside its 4x4 cell: IoU = shape area / 16
    assert b["mbo"] == pytest.approx(float(masks.flatten(1).sum(1).float().mean() / 16), abs=1e-5)
    ds.data = ds.data.exclude("labels")  # a dataset collected before the label maps
    assert "binding" not in evaluate(PerfectMasksModel(), ds, horizons=(1,), seed=0)
