"""Figures a reader understands without the caption (matplotlib; ``pip install -e ".[recipes]"``).

- :func:`rollout_figure`: the real frames above the predicted ones, each column labelled ``t+k``
  with the action taken, and the model's and the copy baseline's pixel error per step;
- :func:`slots_figure`: the frame, a coloured argmax segmentation over it, then one alpha-masked
  view per slot with its index (SLATE / SlotFormer style): collapsed slots look collapsed;
- :func:`horizon_figure`: HITS@1 and MRR against the horizon for every model and its copy
  baseline, the protocol in the title;
- :func:`curves_figure`: scalars logged by training runs (``RUN/logs/scalars/TAG.csv``) against
  the step;
- :func:`line_chart_figure`: lines of :class:`Series` (solid or dashed, with or without markers)
  with a legend beside the plot; :func:`time_to_quality_figure` draws HITS@1 against training
  minutes with it (``docs/time_to_quality_h*.svg``).

Every function returns a ``matplotlib.figure.Figure``; :func:`save_figure` writes it and closes it
(an SVG is the same bytes for the same figure, run after run).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from scipy.optimize import linear_sum_assignment

from torchrl_compas.io.files import atomic_output
from torchrl_compas.metrics.pixels import fg_ari, mse
from torchrl_compas.report.images import action_label
from torchrl_compas.report.logs import logged_tags, read_scalars

SLOT_COLOURS = [
    (0.90, 0.10, 0.29), (0.24, 0.71, 0.29), (0.26, 0.39, 0.85), (1.00, 0.88, 0.10), (0.57, 0.12, 0.71),
    (0.27, 0.94, 0.94), (0.94, 0.20, 0.90), (0.74, 0.96, 0.05), (0.98, 0.75, 0.83), (0.00, 0.50, 0.50),
]  # fmt: skip
"""One colour per slot index (Sasha Trubetskoy's distinct colours)."""

SVG_RC = {"svg.hashsalt": "torchrl_compas", "svg.fonttype": "none"}
"""rcParams :func:`save_figure` writes SVGs under: element ids from a fixed salt (not a random one),
text as ``<text>`` (searchable, small) rather than glyph paths."""


def available() -> bool:
    """Whether matplotlib is installed (the figures are skipped without it)."""
    return importlib.util.find_spec("matplotlib") is not None


def _plt():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('Figures need matplotlib: pip install -e ".[recipes]" (or pip install matplotlib).') from err
    return plt


def _image(frame: torch.Tensor) -> Any:
    """``[3, H, W]`` uint8 or float in [0, 1] -> ``[H, W, 3]`` float numpy for ``imshow``."""
    x = frame.detach().float().cpu()
    if frame.dtype == torch.uint8:
        x = x / 255.0
    return x.clamp(0, 1).permute(1, 2, 0).numpy()


def _margins(
    fig: Any, *, left: float, right: float, top: float, bottom: float, wspace: float = 0.2, hspace: float = 0.2
) -> None:
    """Fixed margins in inches (``wspace`` / ``hspace``: gaps as fractions of a panel): a grid of
    image panels laid out without ``tight_layout``'s or ``bbox_inches="tight"``'s extra draws of
    every panel (a third of a report's time, for a layout its fixed size already knows)."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height, bottom=bottom / height,
                        wspace=wspace, hspace=hspace)  # fmt: skip


def rollout_figure(
    real: torch.Tensor,
    predicted: torch.Tensor,
    actions: torch.Tensor,
    *,
    start: torch.Tensor | None = None,
    env: str | None = None,
    title: str = "",
) -> Any:
    """Real frames ``[T, 3, H, W]`` (top row) above predicted ones (bottom row); column k is step
    ``t+k`` with the action that led to it; below, the model's and the copy baseline's MSE per step.

    Args:
        real: the frames t+1 .. t+T.
        predicted: the model's decoded predictions of the same frames.
        actions: ``[T, A]``, ``actions[k - 1]`` led to frame t+k.
        start: frame t ``[3, H, W]`` (the copy baseline's prediction); default: none drawn and no copy error.
        env: names the action labels (see :func:`action_label`).
        title: figure title.
    """
    plt = _plt()
    t = real.shape[0]
    cols = t + (start is not None)
    fig = plt.figure(figsize=(1.2 * cols + 0.6, 4.2 + 0.3 * bool(title)))
    _margins(fig, left=0.8, right=0.1, top=0.45 + 0.3 * bool(title), bottom=0.45, wspace=0.1, hspace=0.35)
    grid = fig.add_gridspec(3, cols, height_ratios=[1, 1, 0.9])
    offset = 0
    if start is not None:
        ax = fig.add_subplot(grid[0, 0])
        ax.imshow(_image(start), interpolation="nearest")
        ax.set_title("t (start)", fontsize=8)
        ax.set_xticks([]), ax.set_yticks([])
        ax.set_ylabel("ground truth", fontsize=8)
        fig.add_subplot(grid[1, 0]).axis("off")
        offset = 1
    for k in range(t):
        top = fig.add_subplot(grid[0, k + offset])
        top.imshow(_image(real[k]), interpolation="nearest")
        top.set_title(f"t+{k + 1}\n{action_label(actions[k], env)}", fontsize=8)
        bottom = fig.add_subplot(grid[1, k + offset])
        bottom.imshow(_image(predicted[k]), interpolation="nearest")
        for ax in (top, bottom):
            ax.set_xticks([]), ax.set_yticks([])
        if k + offset == 0:
            top.set_ylabel("ground truth", fontsize=8)
        if k == 0:
            bottom.set_ylabel("prediction", fontsize=8)
    ax = fig.add_subplot(grid[2, :])
    steps = list(range(1, t + 1))
    ax.plot(steps, mse(predicted, real).tolist(), "o-", label="model")
    if start is not None:
        ax.plot(steps, mse(start.expand_as(real), real).tolist(), "s--", color="grey", label="copy baseline")
    ax.set_xlabel("steps ahead k")
    ax.set_ylabel("pixel MSE")
    ax.set_xticks(steps)
    ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10, y=1 - 0.08 / fig.get_size_inches()[1], va="top")
    return fig


def match_slots_over_time(attention: torch.Tensor, slots: torch.Tensor | None = None) -> torch.Tensor:
    """Reorder the slots of every frame after the first so that slot k of frame r is the slot
    that best continues slot k of frame r - 1 (Hungarian matching): a slot then keeps its index,
    and its colour, along an episode. The match maximises the masks' overlap, plus, given the
    slot vectors, their cosine similarity (which follows an object that moved off its old cells).

    Args:
        attention: ``[F, K, N]`` masks of consecutive frames.
        slots: optional ``[F, K, D]`` slot vectors of the same frames.

    Returns:
        the same masks ``[F, K, N]``, slots permuted per frame.

    Examples:
        >>> a = torch.tensor([[[1.0, 0.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]]])  # slots swap in frame 1
        >>> match_slots_over_time(a)[1].tolist()
        [[1.0, 0.0], [0.0, 1.0]]
    """
    out, previous = [attention[0]], None if slots is None else slots[0]
    for r in range(1, attention.shape[0]):
        score = out[-1].float() @ attention[r].float().T  # [K previous, K now]: shared mask mass
        score = score / score.sum().clamp_min(1e-12)
        if slots is not None:
            score = score + torch.nn.functional.cosine_similarity(
                previous.float().unsqueeze(1), slots[r].float().unsqueeze(0), dim=-1
            )
        _, cols = linear_sum_assignment(score.cpu().numpy(), maximize=True)
        order = torch.as_tensor(cols)
        out.append(attention[r][order])
        if slots is not None:
            previous = slots[r][order]
    return torch.stack(out)


def slots_figure(
    frames: torch.Tensor,
    attention: torch.Tensor,
    *,
    labels: torch.Tensor | None = None,
    steps: Sequence[int] | None = None,
    slots: torch.Tensor | None = None,
    title: str = "",
) -> Any:
    """Per frame (a row, labelled with its time step): the frame, the ground-truth segmentation
    (given ``labels``), the argmax-slot segmentation in the slot colours over the frame (with its
    FG-ARI against the labels), then each slot's mask as alpha over the frame, titled with its
    index and its share of the frame. Slots are matched across rows
    (:func:`match_slots_over_time`): one colour is one slot along the episode.

    Args:
        frames: ``[F, 3, H, W]`` consecutive frames of one episode.
        attention: ``[F, K, N]`` masks over an ``sqrt(N) x sqrt(N)`` grid (softmax over slots).
        labels: optional ``[F, H, W]`` object label maps (0 background).
        steps: the frames' time steps (default ``0 .. F - 1``).
        slots: optional ``[F, K, D]`` slot vectors, which help match slots across rows.
        title: figure title; the mean FG-ARI is appended when ``labels`` are given.
    """
    plt = _plt()
    f, k, n = attention.shape
    g = int(round(n**0.5))
    h, w = frames.shape[-2:]
    attention = match_slots_over_time(attention.float().cpu(), None if slots is None else slots.float().cpu())
    masks = torch.nn.functional.interpolate(attention.reshape(f * k, 1, g, g), size=(h, w), mode="nearest")
    masks = masks.reshape(f, k, h, w)
    segments = masks.argmax(1)  # [F, H, W]
    colours = torch.tensor([SLOT_COLOURS[i % len(SLOT_COLOURS)] for i in range(k)])  # [K, 3]
    aris = fg_ari(labels.cpu().long(), segments) if labels is not None else None
    steps = list(range(f)) if steps is None else list(steps)
    extra = 3 if labels is not None else 2
    heading = 0.3 if title or labels is not None else 0.0  # the suptitle's line
    fig, axes = plt.subplots(f, k + extra, figsize=(1.3 * (k + extra), 1.45 * f + 0.5 + heading), squeeze=False)
    _margins(fig, left=0.3, right=0.05, top=0.4 + heading, bottom=0.05, wspace=0.08, hspace=0.3)
    for r in range(f):
        image = torch.from_numpy(_image(frames[r]))  # [H, W, 3]
        panels: list[tuple] = [(image, "frame")]
        if labels is not None:
            palette = torch.tensor([(0.0, 0.0, 0.0), *SLOT_COLOURS[::-1]])  # background black
            panels.append((palette[labels[r].long().cpu() % len(palette)], "ground truth"))
        ari = "" if aris is None else f"FG-ARI {float(aris[r]):.2f}"
        panels.append((0.45 * image + 0.55 * colours[segments[r]], "argmax slot" + (f"\n{ari}" if ari else ""), ari))
        for s_ in range(k):
            alpha = masks[r, s_].unsqueeze(-1)  # white where the slot is absent
            share = f"{float(masks[r, s_].mean()):.0%}"
            panels.append((alpha * image + (1 - alpha) * 1.0, f"slot {s_} ({share})", share))
        for c, panel in enumerate(panels):
            image_, label = panel[0], panel[1]
            ax = axes[r, c]
            ax.imshow(image_.clamp(0, 1).numpy(), interpolation="nearest")
            ax.set_xticks([]), ax.set_yticks([])
            colour = colours[c - extra].tolist() if c >= extra else "black"
            if r == 0:
                ax.set_title(label, fontsize=7, color=colour)
            elif len(panel) > 2 and panel[2]:  # later rows: only what changes (share, FG-ARI)
                ax.set_title(panel[2], fontsize=7, color=colour)
        axes[r, 0].set_ylabel(f"t = {steps[r]}", fontsize=8)
    if aris is not None:
        title = f"{title}{': ' if title else ''}FG-ARI {float(aris.nanmean()):.2f} over these frames"
    if title:
        fig.suptitle(title, fontsize=10, y=1 - 0.08 / fig.get_size_inches()[1], va="top")
    return fig


def horizon_figure(results: dict[str, dict[str, Any]], *, title: str = "") -> Any:
    """HITS@1 and MRR against the horizon: a line per model, its copy baseline dashed.

    Args:
        results: display name -> an :func:`~torchrl_compas.metrics.evaluate` result (or its
            :func:`~torchrl_compas.metrics.aggregate`; from a ``metrics.json``: ``read_metrics``).
        title: prefix of the title; the protocol (pool, ties, distance, seed) of the first
            result follows it.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for i, (name, result) in enumerate(results.items()):
        horizons = sorted(result["model"])
        colour = f"C{i}"
        for ax, metric in zip(axes, ("hits_at_1", "mrr"), strict=True):
            model = [_mean(result["model"], h, metric) for h in horizons]
            copy = [_mean(result["copy"], h, metric) for h in horizons]
            ax.plot(horizons, model, "o-", color=colour, label=name)
            ax.plot(horizons, copy, "s--", color=colour, alpha=0.6, label=f"copy ({name})")
    for ax, label in zip(axes, ("HITS@1", "MRR"), strict=True):
        ax.set_xlabel("prediction horizon (steps)")
        ax.set_ylabel(label)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="lower left")
    proto = next(iter(results.values()))["protocol"]
    pool = proto.get("pool_size")
    fig.suptitle(
        f"{title + ': ' if title else ''}pool {pool if pool is not None else 'all'} episodes, "
        f"{proto['ties']} ties, {proto.get('distance_rule', 'hungarian')} distance, seed {proto['seed']}",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def _mean(per_horizon: dict, h: int, metric: str) -> float:
    value = per_horizon[h][metric]
    return float(value[0] if isinstance(value, (list, tuple)) else value)


TAG_NAMES = {
    "loss": ("training loss", "loss"),
    "loss_reconstruction": ("dVAE reconstruction loss L_rec", "MSE"),
    "loss_current_tokens": ("current-frame token loss L_t", "cross-entropy (nats)"),
    "loss_next_tokens": ("next-frame token loss L_t+1", "cross-entropy (nats)"),
    "loss_reward": ("reward loss", "MSE"),
    "loss_slot_dynamics": ("slot-space dynamics loss", "MSE"),
    "loss_transition": ("C-SWM transition loss", "energy"),
    "loss_negative": ("C-SWM negative (hinge) loss", "energy"),
    "tau": ("Gumbel-softmax temperature", "tau"),
    "samples_per_s": ("training speed", "samples / s"),
    "train_minutes": ("training time", "minutes"),
    "hits_at_1": ("HITS@1", "HITS@1"),
    "copy_hits_at_1": ("copy baseline HITS@1", "HITS@1"),
    "mrr": ("MRR", "MRR"),
    "copy_mrr": ("copy baseline MRR", "MRR"),
    "fg_ari": ("FG-ARI of the slot masks", "FG-ARI"),
    "mbo": ("mean best overlap of the slot masks", "mBO"),
    "own_slot_share": ("frames with every object in its own slot", "share of frames"),
    "accuracy_next_tokens": ("next-frame token accuracy (teacher-forced)", "accuracy"),
    "accuracy_current_tokens": ("current-frame token accuracy (teacher-forced)", "accuracy"),
}
"""Readable panel titles and y labels of logged tags, by the tag's last part (``train/loss_next_tokens``
-> ``loss_next_tokens``); a horizon suffix ``_hN`` reads "at N steps"."""

_SECTIONS = {"train": "training batches", "val": "validation", "time": "timing"}


def tag_names(tag: str) -> tuple[str, str]:
    """``(title, y label)`` of a logged tag, e.g. ``"val/hits_at_1_h5"`` -> ``("HITS@1 at 5 steps
    (validation)", "HITS@1")``; a tag this table does not know is spelt out from its parts.

    Examples:
        >>> tag_names("train/loss_next_tokens")
        ('next-frame token loss L_t+1 (training batches)', 'cross-entropy (nats)')
        >>> tag_names("val/copy_hits_at_1_h10")
        ('copy baseline HITS@1 at 10 steps (validation)', 'HITS@1')
        >>> tag_names("val/slot_entropy")
        ('slot entropy (validation)', 'slot entropy')
    """
    section, _, name = tag.rpartition("/")
    horizon = ""
    base, sep, suffix = name.rpartition("_h")
    if sep and suffix.isdigit():
        name, horizon = base, f" at {suffix} steps"
    title, y_label = TAG_NAMES.get(name, (name.replace("_", " "), name.replace("_", " ")))
    where = _SECTIONS.get(section, section.replace("/", " ") if section else "")
    return f"{title}{horizon}" + (f" ({where})" if where else ""), y_label


def curves_figure(run_dirs: Sequence[str | Path], tags: Sequence[str], *, names: Sequence[str] | None = None) -> Any:
    """The logged scalars ``tags`` (e.g. ``"train/loss_next_tokens"``) of each run against the step,
    one panel per tag (``recipes/plot.py curves``), titled and labelled by :func:`tag_names`. A run
    that did not log a tag is left out of its panel; sparse series (validations: at most 40
    points) get a marker at every point; a panel whose runs logged no points says "no data".

    Raises:
        ValueError: a tag that none of the runs logged (the message lists the tags they did log).
    """
    logged = {Path(run): logged_tags(run) for run in run_dirs}
    missing = [tag for tag in tags if not any(tag in run_tags for run_tags in logged.values())]
    if missing:
        found = sorted(set().union(*logged.values()))
        raise ValueError(
            f"No run logged {', '.join(map(repr, missing))} (runs: {', '.join(str(r) for r in logged)}); "
            f"logged tags: {', '.join(found) if found else 'none (trained with logger=csv?)'}. Pick tags from those."
        )
    plt = _plt()
    fig, axes = plt.subplots(1, len(tags), figsize=(4.2 * len(tags), 3.3), squeeze=False)
    names = list(names) if names is not None else [Path(r).name for r in run_dirs]
    for ax, tag in zip(axes[0], tags, strict=True):
        drawn = False
        for run, name in zip(run_dirs, names, strict=True):
            if tag not in logged[Path(run)]:  # a run that did not log this tag
                continue
            points = read_scalars(run, tag)
            if points:
                marker = "o" if len(points) <= 40 else None  # validations: a dot per point
                ax.plot([s for s, _ in points], [v for _, v in points], marker=marker, markersize=3, label=name)
                drawn = True
        title, y_label = tag_names(tag)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("training step")
        ax.set_ylabel(y_label)
        ax.grid(alpha=0.3)
        if not drawn:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="grey")
        elif tag.split("/")[-1].startswith("loss") and all(v > 0 for line in ax.lines for v in line.get_ydata()):
            ax.set_yscale("log")
        if drawn:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


@dataclass
class Series:
    """One line of a :func:`line_chart_figure`.

    Args:
        label: the legend entry.
        x, y: the points ``[P]`` each, in order of ``x``.
        color: a matplotlib colour (None: ``"C{i}"`` for the i-th series).
        dashed: draw a dashed line (e.g. a baseline).
        markers: draw a dot at every point (a series of one point always gets its dot).
    """

    label: str
    x: Sequence[float]
    y: Sequence[float]
    color: str | None = None
    dashed: bool = False
    markers: bool = True

    def __post_init__(self) -> None:
        if len(self.x) != len(self.y):
            raise ValueError(f"Series {self.label!r}: {len(self.x)} x values but {len(self.y)} y values.")
        if not len(self.x):
            raise ValueError(f"Series {self.label!r} has no points.")


def line_chart_figure(
    series: Sequence[Series],
    *,
    title: str = "",
    x_label: str = "",
    y_label: str = "",
    x_range: tuple[float, float] | None = None,
    y_range: tuple[float, float] | None = None,
) -> Any:
    """A line chart of ``series`` with a grid, axis labels and the legend beside the plot.

    Args:
        series: the lines, drawn in order; at least one.
        title, x_label, y_label: text above the plot and on the axes.
        x_range, y_range: fixed ``(low, high)`` of an axis (None: the data's range).

    Examples:
        >>> fig = line_chart_figure([Series("model", [0, 1, 2], [0.1, 0.5, 0.7])], y_range=(0, 1))
        >>> [line.get_label() for line in fig.axes[0].lines], [float(y) for y in fig.axes[0].get_ylim()]
        (['model'], [0.0, 1.0])
    """
    if not series:
        raise ValueError("line_chart_figure needs at least one series.")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for i, s in enumerate(series):
        ax.plot(list(s.x), list(s.y), color=s.color or f"C{i % 10}", linewidth=2, linestyle="--" if s.dashed else "-",
                marker="o" if s.markers or len(s.x) == 1 else None, markersize=4, label=s.label)  # fmt: skip
    if x_range is not None:
        ax.set_xlim(*x_range)
    if y_range is not None:
        ax.set_ylim(*y_range)
    ax.set_title(title, fontsize=11)
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def time_to_quality_figure(runs: Sequence[Mapping[str, Any]], horizon: int, *, title: str = "") -> Any:
    """HITS@1 at ``horizon`` against training minutes: per run, its model solid with markers and its
    copy baseline dashed, in the same colour; x from 0 to the longest run, y from 0 to 1 (each with a
    2% margin).

    Args:
        runs: one ``{"label", "minutes": [P], "model": [P], "copy": [P]}`` per run: a legend name and
            a :func:`~torchrl_compas.training.runs.quality_curve` (what ``recipes/plot.py quality``
            saves as JSON).
        horizon: the prediction horizon, for the axis label and the default title.
        title: figure title (default ``"{horizon}-step HITS@1 vs training time"``).

    Examples:
        >>> run = {"label": "COMPAS", "minutes": [1.0, 2.0], "model": [0.5, 0.9], "copy": [0.4, 0.4]}
        >>> [line.get_label() for line in time_to_quality_figure([run], 5).axes[0].lines]
        ['COMPAS', 'copy (COMPAS encoder)']
    """
    series = []
    for i, run in enumerate(runs):
        color, label = f"C{i % 10}", run["label"]
        series.append(Series(label, run["minutes"], run["model"], color=color))
        series.append(Series(f"copy ({label} encoder)", run["minutes"], run["copy"], color=color, dashed=True,
                             markers=False))  # fmt: skip
    longest = max((max(s.x) for s in series), default=0.0) or 1.0
    # 2% beyond 0 .. 1 and 0 .. longest: the markers on the edges are drawn whole
    return line_chart_figure(series, title=title or f"{horizon}-step HITS@1 vs training time",
                             x_label="training minutes", y_label=f"HITS@1 at {horizon} steps", y_range=(-0.02, 1.02),
                             x_range=(-0.02 * longest, 1.02 * longest))  # fmt: skip


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG (or the format of ``path``'s suffix) and close it, as laid out (the
    figures of this module set their own layout). An ``.svg`` is written under :data:`SVG_RC`
    without a date: the same figure gives the same bytes."""
    plt = _plt()
    path = Path(path)
    kind = path.suffix.lower().lstrip(".") or "png"
    try:
        with atomic_output(path) as tmp:
            if kind == "svg":
                with plt.rc_context(SVG_RC):
                    fig.savefig(tmp, format=kind, metadata={"Date": None})
            else:
                fig.savefig(tmp, format=kind, dpi=dpi)
    finally:
        plt.close(fig)
    return path
