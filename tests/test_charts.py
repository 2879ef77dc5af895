from __future__ import annotations

import re

import pytest

from torchrl_compas.charts import Series, _ticks, line_chart_svg, save_svg


def test_ticks_are_round_and_cover_the_range():
    assert _ticks(0, 1) == [0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert _ticks(0, 47) == [0, 10, 20, 30, 40]
    assert _ticks(3, 7, n=4) == [3, 4, 5, 6, 7]
    assert str(_ticks(-0.0, 1)[0]) == "0.0"  # never a "-0" label


def test_points_land_where_their_values_say():
    svg = line_chart_svg([Series("a", [0, 10], [0.0, 1.0])], y_range=(0, 1), width=400, height=300)
    (points,) = re.findall(r'<polyline points="([^"]+)"', svg)
    (x0, y0), (x1, y1) = [tuple(map(float, p.split(","))) for p in points.split()]
    assert x0 < x1 and y0 > y1  # y grows upwards: value 1 is drawn above value 0
    frame = re.search(r'<rect x="(\d+)" y="(\d+)" width="(\d+)" height="(\d+)" fill="none"', svg)
    left, top, w, h = map(float, frame.groups())
    assert (x0, y0) == (left, top + h) and (x1, y1) == (left + w, top)  # the corners of the plot area


def test_dashed_series_and_legend(tmp_path):
    series = [Series("model", [0, 1], [0.2, 0.4]), Series("copy", [0, 1], [0.1, 0.1], dashed=True, markers=False)]
    svg = line_chart_svg(series, title="t & <x>", x_label="minutes", y_label="HITS@1")
    assert svg.count('stroke-dasharray="6 4"') == 2  # the line and its legend entry
    assert svg.count("<circle") == 2 and "t &amp; &lt;x&gt;" in svg
    path = save_svg(tmp_path / "d" / "c.svg", svg)
    assert path.read_text() == svg


def test_bad_series():
    with pytest.raises(ValueError, match="2 x values but 1 y values"):
        Series("s", [0, 1], [0.5])
    with pytest.raises(ValueError, match="at least one series"):
        line_chart_svg([])
