"""Every experiment script under ``experiments/`` parses its arguments: ``--help`` prints the
usage and exits 0 without running anything. ``results/`` holds outputs only, and the scripts use
TriFinger's public simulation API, never the env's private attributes."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from tests import preloaded

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "experiments").rglob("*.py"))
IDS = [str(s.relative_to(ROOT / "experiments")) for s in SCRIPTS]
PRIVATE = re.compile(r"\._(mujoco|targets_from_action|reward|render|obs|cube_qpos|finger_qpos|ctrl_lo|ctrl_hi)\b")


@pytest.mark.parametrize("script", SCRIPTS, ids=IDS)
def test_help_prints_the_usage(script):
    out = preloaded.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage:"), out.stdout[:200]


def test_there_are_experiments():
    assert len(SCRIPTS) >= 5


def test_results_hold_no_code():
    assert sorted((ROOT / "results").rglob("*.py")) == []


@pytest.mark.parametrize("script", SCRIPTS, ids=IDS)
def test_scripts_use_the_public_env_api(script):
    text = script.read_text()
    assert not PRIVATE.findall(text), f"{script.name} touches an env's private attributes"
    assert "10 * env.action_repeat" not in text  # SUBSTEPS, or better simulate()
