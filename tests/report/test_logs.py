from __future__ import annotations

import pytest

from torchrl_compas.report.logs import quality_curve, read_scalars


def _log(run, tag, rows):
    path = run / "logs" / "scalars" / f"{tag}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{s},{v}\n" for s, v in rows))


def test_read_scalars_keeps_the_last_value_of_a_step(tmp_path):
    _log(tmp_path, "val/x", [(10, 0.5), (20, 0.25), (20, 0.75)])  # step 20 logged again by a resume
    assert read_scalars(tmp_path, "val/x") == [(10, 0.5), (20, 0.75)]
    with pytest.raises(FileNotFoundError, match="curve_horizons"):
        read_scalars(tmp_path, "val/hits_at_1_h5")


def test_quality_curve_pairs_minutes_with_hits(tmp_path):
    _log(tmp_path, "val/train_minutes", [(100, 1.5), (200, 3.0), (300, 4.5)])
    _log(tmp_path, "val/hits_at_1_h5", [(100, 0.2), (200, 0.6), (300, 0.8)])
    _log(tmp_path, "val/copy_hits_at_1_h5", [(200, 0.5), (300, 0.5)])  # a validation without copy: dropped
    assert quality_curve(tmp_path, 5) == {
        "steps": [200, 300],
        "minutes": [3.0, 4.5],
        "model": [0.6, 0.8],
        "copy": [0.5, 0.5],
    }
