"""A plain (non-editable) install has the commands: the wheel holds the package, its Hydra configs
and the console scripts, and ``compas-train`` trains from a folder outside the repository."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = ("compas-train", "compas-evaluate", "compas-export", "compas-plan", "compas-collect")


@pytest.mark.slow
def test_the_wheel_installs_commands_that_train_and_evaluate(tmp_path):
    dist = tmp_path / "dist"
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(dist), str(ROOT)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = dist.glob("torchrl_compas-*.whl")
    env_dir = tmp_path / "venv"
    bin_dir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    # without a pip of its own (ensurepip takes 5-8 s), this interpreter's pip installs into it
    # (pip >= 22.3: --python); an older pip gets the venv's own
    outer = tuple(int(part) for part in importlib.metadata.version("pip").split(".")[:2]) >= (22, 3)
    venv.create(env_dir, with_pip=not outer)
    pip = [sys.executable, "-m", "pip", "--python", str(bin_dir / "python")]
    if not outer:
        pip = [str(bin_dir / "python"), "-m", "pip"]
    installed = subprocess.run([*pip, "install", "-q", "--no-deps", "--no-index", str(wheel)], capture_output=True,
                               text=True, timeout=600)  # fmt: skip
    assert installed.returncode == 0, installed.stderr[-3000:]
    # the dependencies come from this interpreter's site-packages (a path file, so that nothing is
    # downloaded); the package itself only from the wheel
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    site = Path(subprocess.run([str(bin_dir / "python"), "-c", purelib], capture_output=True, text=True,
                               check=True).stdout.strip())  # fmt: skip
    (site / "outer.pth").write_text(sysconfig.get_path("purelib") + "\n")
    where = subprocess.run([str(bin_dir / "python"), "-c", "import torchrl_compas; print(torchrl_compas.__file__)"],
                           capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert where.returncode == 0 and where.stdout.strip().startswith(str(site)), where.stdout + where.stderr
    assert all((bin_dir / c).exists() for c in COMMANDS)
    work = tmp_path / "work"  # outside the repository: no recipes/, no configs beside it
    work.mkdir()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
    train = [str(bin_dir / "compas-train"), "env=shapes", "model=tiny", "env.train_episodes=4", "env.eval_episodes=2",
             "env.steps=10", "env.workers=1", "optim.batch_size=4", "optim.max_steps=3", "optim.dvae_warmup_steps=1",
             "optim.tau_steps=2", "optim.codebook_steps=1", "validation.every=0", "validation.horizons=[1,3]",
             "checkpoint.every=3", "progress=false", "device=cpu", "run_dir=run"]  # fmt: skip
    trained = subprocess.run(train, capture_output=True, text=True, cwd=work, env=env, timeout=600)
    assert trained.returncode == 0, trained.stderr[-3000:]
    assert (work / "run" / "checkpoint.pt").is_file() and (work / "run" / "metrics.json").is_file()
    assert "done: 3 steps" in trained.stdout
    evaluated = subprocess.run([str(bin_dir / "compas-evaluate"), "run", "--horizons", "1"], capture_output=True,
                               text=True, cwd=work, env=env, timeout=600)  # fmt: skip
    assert evaluated.returncode == 0 and "HITS@1" in evaluated.stdout, evaluated.stderr[-3000:]
