"""A run's logged scalars (the CSV logger's ``logs/scalars/TAG.csv``), read back for figures and tables."""

from __future__ import annotations

from pathlib import Path


def scalars_dir(run_dir: str | Path) -> Path:
    """Where a run's CSV logger writes its scalars: ``RUN/logs/scalars`` (one ``TAG.csv`` per tag)."""
    return Path(run_dir) / "logs" / "scalars"


def logged_tags(run_dir: str | Path) -> set[str]:
    """The scalar tags of a run's CSV log: ``RUN/logs/scalars/train/loss.csv`` -> ``"train/loss"``."""
    root = scalars_dir(run_dir)
    return {p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.csv")} if root.is_dir() else set()


def read_scalars(run_dir: str | Path, tag: str) -> list[tuple[int, float]]:
    """``[(step, value), ...]`` of one scalar of a run's CSV log (``logger=csv``), e.g.
    ``read_scalars(run, "val/hits_at_1_h5")``; a value logged twice at a step (a resumed run)
    keeps the last."""
    path = scalars_dir(run_dir) / f"{tag}.csv"
    if not path.exists():
        raise FileNotFoundError(
            f"No scalar log {str(path)!r}: was {str(run_dir)!r} trained with logger=csv"
            + (" and validation.curve_horizons including that horizon?" if "_h" in tag else "?")
        )
    values: dict[int, float] = {}
    for line in path.read_text().splitlines():
        if line.strip():
            step, value = line.split(",")[:2]
            values[int(float(step))] = float(value)
    return sorted(values.items())


def quality_curve(run_dir: str | Path, horizon: int) -> dict[str, list[float]]:
    """HITS@1 at ``horizon`` against training minutes (validation excluded) of a run trained
    with ``validation.curve_horizons`` containing ``horizon``: ``{"minutes", "model", "copy"}``,
    one entry per validation."""
    minutes = dict(read_scalars(run_dir, "val/train_minutes"))
    model = dict(read_scalars(run_dir, f"val/hits_at_1_h{horizon}"))
    copy = dict(read_scalars(run_dir, f"val/copy_hits_at_1_h{horizon}"))
    steps = sorted(set(minutes) & set(model) & set(copy))
    return {"steps": steps, "minutes": [minutes[s] for s in steps], "model": [model[s] for s in steps],
            "copy": [copy[s] for s in steps]}  # fmt: skip
