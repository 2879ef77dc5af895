"""Plots of training runs, one command with two charts: ``curves`` and ``quality``.

    python recipes/plot.py curves runs/shapes-small-seed0                # loss and validation curves
    python recipes/plot.py curves runs/a runs/b --tags train/loss_next_tokens val/hits_at_1 --out ab.png
    python recipes/plot.py quality runs/compas runs/cswm --horizon 5 --out docs/time_to_quality_h5.svg
    python recipes/plot.py quality --points docs/time_to_quality_h5.json --out docs/time_to_quality_h5.svg

``curves``: the CSV scalars a run logs (``RUN/logs/scalars/TAG.csv``) against the step, one panel
per tag (default ``RUN/curves.png`` for one run, else ``curves.png``); recipes/train.py writes the
same figure into the run folder at the end. A tag that no run logged is an error that lists the
logged ones.

``quality`` (time to quality): HITS@1 at one horizon against training minutes, for runs trained
with ``validation.curve_horizons``:

    python recipes/train.py validation.curve_horizons=[5,10] run_dir=runs/compas ...
    python recipes/train.py model=cswm validation.curve_horizons=[5,10] run_dir=runs/cswm ...

One solid line per run (its model's HITS@1 at each validation, on the final evaluation's
protocol: every eval episode unless ``validation.pool_size``, the configured tie rule) and one
dashed line per run for the copy baseline of that run's own encoder. Minutes count training
steps only (validation and checkpoints excluded). Writes an SVG (the same bytes for the same
points) and, beside it, the points as JSON (default ``docs/time_to_quality.svg`` and ``.json``);
``--points FILE.json`` draws such a file again without the runs.

Needs matplotlib (``.[recipes]``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from torchrl_compas.io.files import write_text
from torchrl_compas.report.figures import curves_figure, save_figure, time_to_quality_figure
from torchrl_compas.report.logs import quality_curve, scalars_dir
from torchrl_compas.training.runs import model_name

DEFAULT_TAGS = ("train/loss_reconstruction", "train/loss_next_tokens", "val/hits_at_1")


def _check_logs(runs: list[Path]) -> None:
    missing = [str(r) for r in runs if not scalars_dir(r).is_dir()]
    if missing:
        raise SystemExit(
            f"no CSV logs (RUN/logs/scalars) in {', '.join(missing)}: runs of recipes/train.py with logger=csv"
        )


def _claim(a: argparse.Namespace, outs: list[Path]) -> None:
    """Refuse to replace an existing output without ``--overwrite``."""
    present = [str(o) for o in outs if o.exists() or o.is_symlink()]
    if present and not a.overwrite:
        raise SystemExit(f"{', '.join(present)} already exists: pass --overwrite to replace it, or pick another --out.")


def curves(a: argparse.Namespace) -> None:
    """``RUN/logs/scalars`` of each run, one panel per tag."""
    _check_logs(a.runs)
    out = a.out or (a.runs[0] / "curves.png" if len(a.runs) == 1 else Path("curves.png"))
    try:
        fig = curves_figure(a.runs, a.tags)
    except ValueError as err:  # a tag that no run logged
        raise SystemExit(f"plot.py curves: {err}") from err
    _claim(a, [out])
    print(f"curves: {save_figure(fig, out)}")


def quality(a: argparse.Namespace, p: argparse.ArgumentParser) -> None:
    """HITS@1 at ``--horizon`` against training minutes, from the runs' logs or from ``--points``."""
    if bool(a.runs) == (a.points is not None):
        p.error("quality needs run folders or --points FILE.json (one of the two).")
    if a.labels and len(a.labels) != len(a.runs):
        p.error(f"--labels needs one name per run: {len(a.runs)} runs, {len(a.labels)} labels.")
    if a.points is not None:
        saved = json.loads(a.points.read_text())
        if a.horizon is not None and a.horizon != saved["horizon"]:
            p.error(f"--horizon {a.horizon}, but {a.points} holds horizon {saved['horizon']}: leave --horizon out.")
        horizon, points, ties = saved["horizon"], saved["runs"], saved.get("ties")
    else:
        _check_logs(a.runs)
        horizon, points, tie_rules = a.horizon or 5, {}, set()
        for i, run in enumerate(a.runs):
            cfg = yaml.safe_load((run / "config.yaml").read_text())
            tie_rules.add(cfg["validation"]["ties"])
            points[str(run)] = {"label": a.labels[i] if a.labels else model_name(cfg), **quality_curve(run, horizon)}
        ties = "/".join(sorted(tie_rules))
    title = a.title or f"{horizon}-step HITS@1 vs training time" + (f" (ties {ties})" if ties else "")
    _claim(a, [a.out] + ([a.out.with_suffix(".json")] if a.points is None else []))
    save_figure(time_to_quality_figure(list(points.values()), horizon, title=title), a.out)
    if a.points is None:
        saved = {"horizon": horizon, "ties": ties, "runs": points}
        write_text(a.out.with_suffix(".json"), json.dumps(saved, indent=1))
        print(f"wrote {a.out} and {a.out.with_suffix('.json')}")
    else:
        print(f"wrote {a.out} from {a.points}")


def main(argv: list[str] | None = None) -> None:
    head, rest = __doc__.split("\n\n", 1)
    p = argparse.ArgumentParser(description=head, epilog=rest, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="chart", required=True)
    c = sub.add_parser("curves", help="logged scalars against the step, one panel per tag (PNG)")
    c.add_argument("runs", nargs="+", type=Path, help="run folders of recipes/train.py (logger=csv)")
    c.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), help="logged scalar tags, one panel each")
    c.add_argument("--out", type=Path, default=None, help="default: RUN/curves.png for one run, else curves.png")
    c.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    q = sub.add_parser("quality", help="HITS@1 at one horizon against training minutes (SVG and JSON)")
    q.add_argument("runs", nargs="*", type=Path, help="run folders of recipes/train.py (logger=csv)")
    q.add_argument("--points", type=Path, default=None, help="draw a JSON this command wrote instead of runs")
    q.add_argument("--horizon", type=int, default=None, help="the prediction horizon to plot (default 5)")
    q.add_argument("--labels", nargs="*", default=None, help="legend names, one per run (default: the model's)")
    q.add_argument("--out", type=Path, default=Path("docs/time_to_quality.svg"))
    q.add_argument("--title", default=None)
    q.add_argument("--overwrite", action="store_true", help="replace an existing --out (and its .json)")
    a = p.parse_args(argv)
    if a.chart == "curves":
        curves(a)
    else:
        quality(a, q)


if __name__ == "__main__":
    main()
