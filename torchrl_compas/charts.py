"""Line charts as self-contained SVG (no plotting library): training curves for ``docs/``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
"""Line colours, in the order series are given (a series may name its own)."""


@dataclass
class Series:
    """One line of a chart.

    Args:
        label: the legend entry.
        x, y: the points, in order of ``x``.
        color: an SVG colour (None: the next of :data:`PALETTE`).
        dashed: draw a dashed line (e.g. a baseline).
        markers: draw a dot at every point.
    """

    label: str
    x: list[float]
    y: list[float]
    color: str | None = None
    dashed: bool = False
    markers: bool = True

    def __post_init__(self) -> None:
        if len(self.x) != len(self.y):
            raise ValueError(f"Series {self.label!r}: {len(self.x)} x values but {len(self.y)} y values.")
        if not self.x:
            raise ValueError(f"Series {self.label!r} has no points.")


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values covering ``[lo, hi]``."""
    span = hi - lo
    raw = span / max(n, 1)
    step = 10 ** math.floor(math.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if raw <= m * step:
            step *= m
            break
    first = -(-lo // step) * step
    ticks, t = [], first
    while t <= hi + 1e-9 * span:
        ticks.append(round(t, 10) + 0.0)  # + 0.0: no "-0" label
        t += step
    return ticks


def line_chart_svg(
    series: list[Series],
    title: str = "",
    x_label: str = "",
    y_label: str = "",
    y_range: tuple[float, float] | None = None,
    x_range: tuple[float, float] | None = None,
    width: int = 640,
    height: int = 400,
) -> str:
    """An SVG line chart of ``series`` with axes, ticks and a legend.

    Args:
        series: the lines; at least one.
        title, x_label, y_label: text above the plot and on the axes.
        y_range: fixed ``(low, high)`` of the y axis (None: the data's range).
        x_range: the same for the x axis.
        width, height: the picture's size in pixels.

    Returns:
        The SVG document as a string.

    Examples:
        >>> svg = line_chart_svg([Series("model", [0, 1, 2], [0.1, 0.5, 0.7])], y_range=(0, 1))
        >>> svg.startswith("<svg") and "model" in svg and svg.count("<circle") == 3
        True
    """
    if not series:
        raise ValueError("line_chart_svg needs at least one series.")
    xs = [v for s in series for v in s.x]
    ys = [v for s in series for v in s.y]
    x0, x1 = x_range if x_range is not None else (min(xs), max(xs))
    y0, y1 = y_range if y_range is not None else (min(ys), max(ys))
    if x1 == x0:
        x1 = x0 + 1
    if y1 == y0:
        y1 = y0 + 1
    left, right, top, bottom = 64, 180, 36 if title else 16, 52
    pw, ph = width - left - right, height - top - bottom

    def px(x: float) -> float:
        return left + (x - x0) / (x1 - x0) * pw

    def py(y: float) -> float:
        return top + (1 - (y - y0) / (y1 - y0)) * ph

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
    ]
    if title:
        out.append(f'<text x="{left + pw / 2}" y="20" text-anchor="middle" font-size="14">{escape(title)}</text>')
    for t in _ticks(y0, y1):
        out.append(f'<line x1="{left}" x2="{left + pw}" y1="{py(t):.1f}" y2="{py(t):.1f}" stroke="#e5e5e5"/>')
        out.append(f'<text x="{left - 6}" y="{py(t) + 4:.1f}" text-anchor="end">{t:g}</text>')
    for t in _ticks(x0, x1):
        out.append(f'<line x1="{px(t):.1f}" x2="{px(t):.1f}" y1="{top + ph}" y2="{top + ph + 4}" stroke="black"/>')
        out.append(f'<text x="{px(t):.1f}" y="{top + ph + 18}" text-anchor="middle">{t:g}</text>')
    out.append(f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="black"/>')
    if x_label:
        out.append(f'<text x="{left + pw / 2}" y="{height - 12}" text-anchor="middle">{escape(x_label)}</text>')
    if y_label:
        out.append(
            f'<text transform="translate(16 {top + ph / 2}) rotate(-90)" text-anchor="middle">{escape(y_label)}</text>'
        )
    for i, s in enumerate(series):
        color = s.color or PALETTE[i % len(PALETTE)]
        dash = ' stroke-dasharray="6 4"' if s.dashed else ""
        points = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in zip(s.x, s.y, strict=True))
        out.append(f'<polyline points="{points}" fill="none" stroke="{color}" stroke-width="2"{dash}/>')
        if s.markers:
            dots = zip(s.x, s.y, strict=True)
            out += [f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="3" fill="{color}"/>' for x, y in dots]
        ly = top + 14 + 18 * i
        out.append(
            f'<line x1="{left + pw + 12}" x2="{left + pw + 36}" y1="{ly}" y2="{ly}" '
            f'stroke="{color}" stroke-width="2"{dash}/>'
        )
        out.append(f'<text x="{left + pw + 42}" y="{ly + 4}">{escape(s.label)}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def save_svg(path: str | Path, svg: str) -> Path:
    """Write an SVG document (creating the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(svg)
    return path
