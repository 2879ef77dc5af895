"""The figures say what they show: labelled rows and columns, actions, slot indices, the protocol."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
import torch

pytest.importorskip("matplotlib")

from torchrl_compas.report.figures import (  # noqa: E402
    Series,
    action_label,
    curves_figure,
    horizon_figure,
    line_chart_figure,
    match_slots_over_time,
    rollout_figure,
    save_figure,
    slots_figure,
    time_to_quality_figure,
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


def _log(run, tag, text):
    path = run / "logs" / "scalars" / f"{tag}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_curves_figure_reads_the_logged_scalars(tmp_path):
    _log(tmp_path / "run", "train/loss_next_tokens", "1,2.0\n2,1.0\n3,0.5\n")
    fig = curves_figure([tmp_path / "run"], ["train/loss_next_tokens"])
    line = fig.axes[0].lines[0]
    assert list(line.get_xdata()) == [1, 2, 3] and list(line.get_ydata()) == [2.0, 1.0, 0.5]


def test_curves_figure_draws_a_one_point_series_and_skips_a_run_without_the_tag(tmp_path):
    _log(tmp_path / "a", "val/hits_at_1", "100,0.5\n")  # one validation
    _log(tmp_path / "a", "train/loss", "1,2.0\n2,1.0\n")
    _log(tmp_path / "b", "train/loss", "1,3.0\n2,1.5\n")  # b never validated
    fig = curves_figure([tmp_path / "a", tmp_path / "b"], ["val/hits_at_1", "train/loss"])
    (point,) = fig.axes[0].lines  # only run a logged val/hits_at_1
    assert point.get_label() == "a" and point.get_marker() == "o" and list(point.get_ydata()) == [0.5]
    assert [line.get_label() for line in fig.axes[1].lines] == ["a", "b"]
    assert all(line.get_marker() == "o" for line in fig.axes[1].lines)  # sparse lines: a dot per point
    # readable titles and y labels, not raw tags
    assert fig.axes[0].get_title() == "HITS@1 (validation)" and fig.axes[0].get_ylabel() == "HITS@1"
    assert fig.axes[1].get_title() == "training loss (training batches)"


def test_curves_figure_says_no_data_and_leaves_dense_lines_without_dots(tmp_path):
    _log(tmp_path / "a", "train/loss", "".join(f"{i},{1 / i}\n" for i in range(1, 101)))
    _log(tmp_path / "a", "val/mrr", "")  # logged, but no validation row yet
    fig = curves_figure([tmp_path / "a"], ["train/loss", "val/mrr"])
    assert fig.axes[0].lines[0].get_marker() in (None, "None", "")  # 100 points: a line
    assert not fig.axes[1].lines and [t.get_text() for t in fig.axes[1].texts] == ["no data"]


def test_curves_figure_names_a_tag_no_run_logged_and_the_logged_ones(tmp_path):
    _log(tmp_path / "run", "train/loss", "1,2.0\n")
    _log(tmp_path / "run", "val/hits_at_1", "1,0.5\n")
    with pytest.raises(ValueError, match=r"No run logged 'val/mrr' .*logged tags: train/loss, val/hits_at_1\."):
        curves_figure([tmp_path / "run"], ["train/loss", "val/mrr"])
    with pytest.raises(ValueError, match=r"logged tags: none \(trained with logger=csv\?\)"):
        curves_figure([tmp_path / "empty"], ["train/loss"])


def _svg_texts(path) -> list[str]:
    return ["".join(t.itertext()) for t in ET.parse(path).iter("{http://www.w3.org/2000/svg}text")]


def test_line_chart_svg_is_the_same_bytes_every_time_and_holds_its_text(tmp_path):
    def chart():
        series = [Series("model", [0, 1, 2], [0.2, 0.5, 0.7]), Series("copy", [0, 1, 2], [0.1, 0.1, 0.1], dashed=True)]
        return line_chart_figure(series, title="t & <x>", x_label="minutes", y_label="HITS@1", y_range=(0, 1))

    first = save_figure(chart(), tmp_path / "d" / "a.svg").read_bytes()
    assert save_figure(chart(), tmp_path / "b.svg").read_bytes() == first  # a new figure, the same file
    assert b"t &amp; &lt;x&gt;" in first and b"<dc:date>" not in first
    texts = _svg_texts(tmp_path / "b.svg")
    assert {"t & <x>", "minutes", "HITS@1", "model", "copy"} <= set(texts)  # title, axes, legend
    assert {"0.0", "0.2", "1.0"} <= set(texts)  # the y ticks


def test_line_chart_ticks_are_round_and_cover_the_range():
    fig = line_chart_figure([Series("a", [0, 47], [0.0, 1.0])], x_range=(0, 47), y_range=(0, 1))
    ax = fig.axes[0]
    assert [t for t in ax.get_xticks() if 0 <= t <= 47] == [0, 10, 20, 30, 40]
    assert [round(t, 10) for t in ax.get_yticks() if 0 <= t <= 1] == [0, 0.2, 0.4, 0.6, 0.8, 1.0]
    fig = line_chart_figure([Series("a", [-0.0, 1.0], [-0.0, 1.0])], x_range=(-0.0, 1), y_range=(-0.0, 1))
    fig.canvas.draw()
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
    assert labels[0] == "0.0" and not any(label.startswith(("-0", "\u22120")) for label in labels)  # never "-0"


def test_line_chart_points_land_where_their_values_say():
    fig = line_chart_figure([Series("a", [0, 10], [0.0, 1.0])], x_range=(0, 10), y_range=(0, 1))
    ax = fig.axes[0]
    (line,) = ax.lines
    assert list(line.get_xdata()) == [0, 10] and list(line.get_ydata()) == [0.0, 1.0]
    (x0, y0), (x1, y1) = ax.transData.transform([(0, 0.0), (10, 1.0)])
    assert x0 < x1 and y0 < y1  # display y grows upwards: value 1 is drawn above value 0
    box = ax.get_window_extent()
    assert (x0, y0, x1, y1) == pytest.approx((box.x0, box.y0, box.x1, box.y1))  # the corners of the plot area


def test_line_chart_dashed_series_markers_and_legend():
    series = [Series("model", [0, 1], [0.2, 0.4]), Series("copy", [0, 1], [0.1, 0.1], dashed=True, markers=False)]
    fig = line_chart_figure(series, title="t", x_label="minutes", y_label="HITS@1")
    model, copy = fig.axes[0].lines
    assert (model.get_linestyle(), model.get_marker()) == ("-", "o")
    assert copy.get_linestyle() == "--" and copy.get_marker() in (None, "None", "")
    legend = fig.axes[0].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["model", "copy"]
    assert [h.get_linestyle() for h in legend.legend_handles] == ["-", "--"]  # the legend shows the dash too
    assert (model.get_color(), copy.get_color()) == ("C0", "C1")  # the next colour when none is given


def test_a_one_point_series_is_a_marker():
    fig = line_chart_figure([Series("copy", [3.0], [0.5], dashed=True, markers=False)])
    (line,) = fig.axes[0].lines
    assert line.get_marker() == "o" and list(line.get_xdata()) == [3.0]


def test_bad_series():
    with pytest.raises(ValueError, match="2 x values but 1 y values"):
        Series("s", [0, 1], [0.5])
    with pytest.raises(ValueError, match="'s' has no points"):
        Series("s", [], [])
    with pytest.raises(ValueError, match="at least one series"):
        line_chart_figure([])


def test_time_to_quality_figure_pairs_each_model_with_its_copy():
    runs = [{"label": "COMPAS", "minutes": [1.0, 4.0], "model": [0.2, 0.9], "copy": [0.5, 0.5]},
            {"label": "C-SWM", "minutes": [6.0], "model": [0.8], "copy": [0.4]}]  # fmt: skip
    fig = time_to_quality_figure(runs, 5)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["COMPAS", "copy (COMPAS encoder)", "C-SWM", "copy (C-SWM encoder)"]
    assert [line.get_color() for line in ax.lines] == ["C0", "C0", "C1", "C1"]
    assert [line.get_linestyle() for line in ax.lines] == ["-", "--", "-", "--"]
    assert ax.lines[3].get_marker() == "o"  # C-SWM's copy has one point: a marker, not an invisible line
    assert ax.get_xlim() == pytest.approx((-0.12, 6.12)) and ax.get_ylim() == pytest.approx((-0.02, 1.02))
    assert (ax.get_title(), ax.get_xlabel(), ax.get_ylabel()) == (
        "5-step HITS@1 vs training time", "training minutes", "HITS@1 at 5 steps")  # fmt: skip


def test_action_labels():
    assert action_label(torch.eye(20)[0], "shapes") == "obj 0 ↑"
    assert action_label(torch.eye(6)[5].bool(), "pong") == "a=5"
    assert action_label(torch.tensor([3.0, 4.0]), "trifinger_push") == "|a|=5.00"


def test_slots_keep_their_index_across_frames_even_when_their_object_moves():

    masks = torch.zeros(2, 3, 4)
    masks[0, 0, 0] = masks[0, 1, 1] = masks[0, 2, 2:] = 1.0  # frame 0: slots 0, 1, 2
    masks[1, 2, 0] = masks[1, 0, 3] = masks[1, 1, 1:3] = 1.0  # frame 1, in another slot order; objects moved
    vectors = torch.eye(3).unsqueeze(0).repeat(2, 1, 1)
    vectors[1] = vectors[1][[2, 0, 1]]  # frame 1's rows are frame 0's slots 2, 0, 1
    matched = match_slots_over_time(masks, vectors)
    assert torch.equal(matched[1], masks[1][[1, 2, 0]])  # the slot vectors decide where the masks mislead
    assert torch.equal(match_slots_over_time(masks)[1], masks[1][[2, 1, 0]])  # masks alone: by overlap
