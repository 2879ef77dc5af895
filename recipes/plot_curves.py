"""Time to quality: HITS@1 at one horizon against training minutes, for runs trained with
``validation.curve_horizons``.

    python recipes/train.py validation.curve_horizons=[5,10] run_dir=runs/compas ...
    python recipes/train.py model=cswm validation.curve_horizons=[5,10] run_dir=runs/cswm ...
    python recipes/plot_curves.py runs/compas runs/cswm --horizon 5 --out docs/time_to_quality_h5.svg

One solid line per run (its model's HITS@1 at each validation, on the final evaluation's
protocol: every eval episode unless ``validation.pool_size``, the configured tie rule) and one
dashed line per run for the copy baseline of that run's own encoder. Minutes count training
steps only (validation and checkpoints excluded). Writes an SVG and, beside it, the points as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from torchrl_compas.charts import PALETTE, Series, line_chart_svg, save_svg
from torchrl_compas.training.runs import model_name, quality_curve


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("runs", nargs="+", type=Path, help="run folders of recipes/train.py (logger=csv)")
    p.add_argument("--horizon", type=int, default=5, help="the prediction horizon to plot (default 5)")
    p.add_argument("--labels", nargs="*", default=None, help="legend names, one per run (default: the model's)")
    p.add_argument("--out", type=Path, default=Path("docs/time_to_quality.svg"))
    p.add_argument("--title", default=None)
    a = p.parse_args()
    if a.labels and len(a.labels) != len(a.runs):
        p.error(f"--labels needs one name per run: {len(a.runs)} runs, {len(a.labels)} labels.")

    series, points, ties = [], {}, set()
    for i, run in enumerate(a.runs):
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        label = a.labels[i] if a.labels else model_name(cfg)
        ties.add(cfg["validation"]["ties"])
        curve = quality_curve(run, a.horizon)
        color = PALETTE[i % len(PALETTE)]
        series.append(Series(label, curve["minutes"], curve["model"], color=color))
        series.append(
            Series(f"copy ({label} encoder)", curve["minutes"], curve["copy"], color=color, dashed=True, markers=False)
        )
        points[str(run)] = {"label": label, **curve}
    title = a.title or f"{a.horizon}-step HITS@1 vs training time (ties {'/'.join(sorted(ties))})"
    longest = max(max(s.x) for s in series)
    svg = line_chart_svg(series, title=title, x_label="training minutes", y_label=f"HITS@1 at {a.horizon} steps",
                         y_range=(0, 1), x_range=(0, longest))  # fmt: skip
    save_svg(a.out, svg)
    a.out.with_suffix(".json").write_text(json.dumps({"horizon": a.horizon, "runs": points}, indent=1))
    print(f"wrote {a.out} and {a.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
