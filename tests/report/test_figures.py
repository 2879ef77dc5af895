"""The figures say what they show: labelled rows and columns, actions, slot indices, the protocol."""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("matplotlib")

from torchrl_compas.figures import (  # noqa: E402
    action_label,
    curves_figure,
    horizon_figure,
    rollout_figure,
    save_figure,
    slots_figure,
)


def _texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
        legend = ax.get_legend()
        if legend is not None:
            out += [t.get_text() for t in legend.get_texts()]
    return [t for t in out if t]


def test_rollout_figure_labels_rows_steps_actions_and_errors(tmp_path):
    real = torch.randint(0, 256, (3, 3, 8, 8), dtype=torch.uint8)
    pred = real.float() / 255
    actions = torch.eye(20)[[9, 0, 19]]
    fig = rollout_figure(real, pred, actions, start=real[0], env="shapes", title="t")
    texts = _texts(fig)
    assert "ground truth" in texts and "prediction" in texts and "t (start)" in texts
    assert "t+1\nobj 2 →" in texts and "t+3\nobj 4 ←" in texts
    assert "model" in texts and "copy baseline" in texts and "pixel MSE" in texts
    errors = fig.axes[-1].lines[0].get_ydata()
    assert list(errors) == [0.0, 0.0, 0.0]  # a perfect prediction has no error
    assert save_figure(fig, tmp_path / "r.png").stat().st_size > 0


def test_slots_figure_has_the_frame_the_segmentation_and_one_panel_per_slot():
    frames = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8)
    attention = torch.softmax(torch.randn(2, 4, 16), dim=1)
    fig = slots_figure(frames, attention)
    assert len(fig.axes) == 2 * (4 + 2)
    titles = [ax.get_title() for ax in fig.axes[:6]]
    assert titles[:2] == ["frame", "argmax slot"] and all(t.startswith(f"slot {i} (") for i, t in enumerate(titles[2:]))
    collapsed = torch.zeros(1, 4, 16)
    collapsed[:, 0] = 1.0  # one slot takes everything
    titles = [ax.get_title() for ax in slots_figure(frames[:1], collapsed).axes]
    assert titles[2] == "slot 0 (100%)" and titles[3:] == ["slot 1 (0%)", "slot 2 (0%)", "slot 3 (0%)"]


def test_horizon_figure_names_the_protocol_and_draws_every_model_with_its_copy():
    protocol = {"pool_size": 200, "ties": "pessimistic", "distance_rule": "hungarian", "seed": 0, "horizons": [1, 5]}
    one = {"protocol": protocol, "model": {1: {"hits_at_1": 0.9, "mrr": 0.95}, 5: {"hits_at_1": 0.7, "mrr": 0.8}},
           "copy": {1: {"hits_at_1": 0.8, "mrr": 0.9}, 5: {"hits_at_1": 0.5, "mrr": 0.6}}}  # fmt: skip
    aggregated = {**one, "model": {h: {m: (v, 0.1) for m, v in d.items()} for h, d in one["model"].items()}}
    fig = horizon_figure({"COMPAS": one, "C-SWM": aggregated}, title="Shapes")
    assert "Shapes: pool 200 episodes, pessimistic ties, hungarian distance, seed 0" in _texts(fig)
    hits = fig.axes[0]
    assert len(hits.lines) == 4 and list(hits.lines[0].get_ydata()) == [0.9, 0.7]


def test_curves_figure_reads_the_logged_scalars(tmp_path):
    scalars = tmp_path / "run" / "logs" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "train").mkdir()
    (scalars / "train" / "loss_next_tokens.csv").write_text("1,2.0\n2,1.0\n3,0.5\n")
    fig = curves_figure([tmp_path / "run"], ["train/loss_next_tokens"])
    line = fig.axes[0].lines[0]
    assert list(line.get_xdata()) == [1, 2, 3] and list(line.get_ydata()) == [2.0, 1.0, 0.5]


def test_action_labels():
    assert action_label(torch.eye(20)[0], "shapes") == "obj 0 ↑"
    assert action_label(torch.eye(6)[5].bool(), "pong") == "a=5"
    assert action_label(torch.tensor([3.0, 4.0]), "trifinger_push") == "|a|=5.00"


def test_slots_keep_their_index_across_frames_even_when_their_object_moves():
    from torchrl_compas.figures import match_slots_over_time

    masks = torch.zeros(2, 3, 4)
    masks[0, 0, 0] = masks[0, 1, 1] = masks[0, 2, 2:] = 1.0  # frame 0: slots 0, 1, 2
    masks[1, 2, 0] = masks[1, 0, 3] = masks[1, 1, 1:3] = 1.0  # frame 1, in another slot order; objects moved
    vectors = torch.eye(3).unsqueeze(0).repeat(2, 1, 1)
    vectors[1] = vectors[1][[2, 0, 1]]  # frame 1's rows are frame 0's slots 2, 0, 1
    matched = match_slots_over_time(masks, vectors)
    assert torch.equal(matched[1], masks[1][[1, 2, 0]])  # the slot vectors decide where the masks mislead
    assert torch.equal(match_slots_over_time(masks)[1], masks[1][[2, 1, 0]])  # masks alone: by overlap
