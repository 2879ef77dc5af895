"""The training recipe end to end, in subprocesses with tiny overrides (2D Shapes, tiny model)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import resource
import shlex
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from tests import preloaded
from torchrl_compas import COMPASWorldModel
from torchrl_compas.data.integrity import file_sha256
from torchrl_compas.io.checkpoint import non_finite
from torchrl_compas.report.logs import quality_curve
from torchrl_compas.training.config import LOGGER_PACKAGES, TrainConfig, check_config

ROOT = Path(__file__).resolve().parents[2]
TRAIN = ROOT / "recipes" / "train.py"
CONFIG = ROOT / "torchrl_compas" / "cli" / "config"


def _args(tmp: Path, run: str, *extra: str) -> list[str]:
    return [
        "env=shapes",
        "model=tiny",
        f"env.data_root={tmp / 'data'}",
        "env.train_episodes=4",
        "env.eval_episodes=2",
        "env.steps=10",
        "env.workers=1",
        f"run_dir={tmp / run}",
        "optim.batch_size=4",
        "optim.max_steps=6",
        "optim.dvae_warmup_steps=2",  # both phases of the quick experiment's schedule in 6 steps
        "optim.codebook_steps=2",
        "optim.tau_steps=4",
        "validation.every=3",
        "validation.batches=1",
        "validation.horizons=[1,3]",
        "checkpoint.every=3",
        "logger.every=1",
        "progress=false",
        "device=cpu",
        *extra,
    ]


NO_REPORT = "validation.final_eval=false"
"""For runs a test reads only the checkpoints and logs of: no final evaluation and its figures (3 s a run)."""


def _run(args: list[str], launcher: list[str] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    cmd = (launcher or [sys.executable]) + [str(TRAIN), *args]
    return preloaded.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)


def _final_params(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "checkpoint.pt", weights_only=True)["model"]


def test_smoke_run_writes_a_run_folder(tmp_path):
    res = _run(_args(tmp_path, "run", "validation.curve_horizons=[3]"))
    assert res.returncode == 0, res.stderr[-3000:]
    run = tmp_path / "run"
    assert (run / "config.yaml").exists() and (run / "checkpoint.pt").exists()
    saved = torch.load(run / "checkpoint.pt", weights_only=True)
    assert saved["step"] == 6 and saved["config"]["env"]["name"] == "shapes"
    logs = run / "logs" / "scalars"
    for tag in ("train/loss_reconstruction", "train/loss_next_tokens", "train/tau", "time/samples_per_s",
                "val/accuracy_next_tokens", "val/hits_at_1", "val/mrr"):  # fmt: skip
        assert (logs / f"{tag}.csv").exists(), tag
    # the time-to-quality curve: the final protocol at horizon 3 at both validations, against
    # training minutes that grow and that the checkpoint carries
    curve = quality_curve(run, 3)
    assert curve["steps"] == [3, 6] and 0 < curve["minutes"][0] < curve["minutes"][1]
    assert all(0 <= v <= 1 for v in curve["model"] + curve["copy"])
    assert saved["train_seconds"] == pytest.approx(curve["minutes"][1] * 60, rel=0.5)
    assert "3-step HITS@1" in res.stdout
    assert "loss " in res.stdout and "done: 6 steps" in res.stdout
    assert "| copy baseline |" in res.stdout and "report: " in res.stdout
    for name in ("metrics.json", "report.md", "slot_masks.png", "rollout.png"):
        assert (run / name).exists(), name
    # progress=false still prints validation lines, and train.log keeps them; hparams are logged
    log = (run / "train.log").read_text()
    assert "step 3: val loss" in log and "done: 6 steps" in log and "| copy baseline |" in log
    assert "optim.lr: " in next((run / "logs" / "texts").glob("hparams*.txt")).read_text()
    # each validation logs the rollout (real beside predicted) and the slot masks through log_video
    videos = run / "logs" / "videos" / "val"
    rollout = torch.load(videos / "rollout_6.pt", weights_only=True)
    assert rollout.dtype == torch.uint8 and rollout.shape == (1, 9, 3, 32, 64)
    assert rollout[0, :, :, :, :32].any()  # the real frames (Shapes objects on black) on the left
    assert (videos / "slot_masks_3.pt").exists() and (run / "curves.png").exists()
    # the checkpoint describes its model and its command; the export loads with no data
    assert saved["world_model"]["action_size"] == 20 and saved["world_model"]["discrete"]
    assert saved["command"].startswith("python recipes/train.py env=shapes model=tiny")
    out = tmp_path / "export"
    exported = preloaded.run([sys.executable, str(ROOT / "recipes" / "export.py"), str(run), str(out)],
                              capture_output=True, text=True, cwd=ROOT, timeout=300)  # fmt: skip
    assert exported.returncode == 0, exported.stderr[-3000:]
    # the export goes back into the recipes like its run: the same numbers on the eval split its
    # training.json names, its report under evaluations/ (the export's files stay as exported)
    evaluate = [sys.executable, str(ROOT / "recipes" / "evaluate.py"), str(out), "--horizons", "1", "3"]
    evaluated = preloaded.run(evaluate, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    again = json.loads(next((out / "evaluations").glob("*/metrics.json")).read_text())
    trained = json.loads((run / "metrics.json").read_text())
    for h in ("1", "3"):  # to float rounding: the two processes may run other thread counts
        assert again["model"][h] == pytest.approx(trained["model"][h], rel=1e-4, abs=1e-6), h
    assert again["checkpoint"] == {"step": 6, "sha256": file_sha256(out / "model.safetensors")}
    assert not (out / "metrics.json").exists()
    shutil.rmtree(tmp_path / "data")  # no dataset from here on

    model = COMPASWorldModel.from_pretrained(out)
    for k, v in model.state_dict().items():
        assert torch.equal(v, saved["model"][k]), k
    card = (out / "README.md").read_text()
    assert "| copy baseline |" in card and saved["command"] in card and "![rollout.png](rollout.png)" in card
    # the card carries the final diagnostics and every warning the run printed (a 6-step run has some)
    assert "## Diagnostics and warnings" in card and "| tokens_distinct |" in card
    warned = [line for line in log.splitlines() if line.startswith("warning")]
    assert warned and all(w.strip() in card for w in warned)
    assert {"model.safetensors", "config.json", "training.json", "rollout.png"} <= {p.name for p in out.iterdir()}
    # an export never lands in a run folder, never replaces another unasked, never writes through a link
    export = [sys.executable, str(ROOT / "recipes" / "export.py")]
    weights = (out / "model.safetensors").read_bytes()
    for target, message in ((run, "OUT must differ from RUN"), (out, "already holds an export")):
        refused = preloaded.run([*export, str(run), str(target)], capture_output=True, text=True, cwd=ROOT)
        assert refused.returncode != 0 and message in refused.stderr, refused.stderr[-2000:]
    other = tmp_path / "other-run"
    other.mkdir()
    shutil.copy2(run / "checkpoint.pt", other / "checkpoint.pt")
    refused = preloaded.run([*export, str(run), str(other)], capture_output=True, text=True, cwd=ROOT)
    assert refused.returncode != 0 and "holds a training run (checkpoint.pt)" in refused.stderr
    assert not (other / "config.json").exists() and (out / "model.safetensors").read_bytes() == weights
    outside = tmp_path / "precious.txt"
    outside.write_text("keep")
    (out / "README.md").unlink()
    (out / "README.md").symlink_to(outside)
    (out / "rollout.gif").write_text("stale")
    again = preloaded.run([*export, str(run), str(out), "--overwrite"], capture_output=True, text=True, cwd=ROOT)
    assert again.returncode == 0, again.stderr[-3000:]
    assert outside.read_text() == "keep" and not (out / "README.md").is_symlink()
    gif = out / "rollout.gif"  # the old export's file is gone (the run has none, or the export copies its own)
    assert not gif.exists() or gif.read_bytes() == (run / "rollout.gif").read_bytes()

    # the disk fills up mid-export (a per-process file-size limit; SIGXFSZ ignored, so writes fail):
    # the error names the file and the free space, and no half export is left behind
    def full_disk():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))

    full = preloaded.run([*export, str(run), str(tmp_path / "full")], capture_output=True, text=True, cwd=ROOT,
                          preexec_fn=full_disk)  # fmt: skip
    assert full.returncode != 0 and "Could not write" in full.stderr and "MB are free" in full.stderr, full.stderr
    assert not (tmp_path / "full").exists()


@pytest.mark.slow
def test_resume_gives_the_same_run(tmp_path):
    # the interruption is simulated by a shorter first run; a cosine schedule depends on the run's
    # length, so this test keeps the rates constant (a real interruption keeps the config)
    # Dead-code splits at every step of a 4-step dVAE warm start: the interruption falls among them.
    const = ("optim.lr_schedule=constant", "optim.dvae_warmup_steps=4", "optim.split_codes_every=1",
             "optim.split_codes_min_error=0", NO_REPORT)  # fmt: skip
    straight = _run(_args(tmp_path, "straight", *const))
    assert straight.returncode == 0, straight.stderr[-3000:]
    splits = (tmp_path / "straight" / "logs" / "scalars" / "train" / "codes_split.csv").read_text().split()
    assert float(splits[-1].split(",")[1]) > 0  # codes were split
    # the first 3 steps lie within the warm start: allowed for this stand-in of a killed run
    first = _run(_args(tmp_path, "resumed", "optim.max_steps=3", "optim.allow_dvae_only=true", *const))
    assert first.returncode == 0, first.stderr[-3000:]
    second = _run(_args(tmp_path, "resumed", "resume=true", *const))
    assert second.returncode == 0, second.stderr[-3000:]
    a, b = _final_params(tmp_path / "straight"), _final_params(tmp_path / "resumed")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_a_divergence_names_a_checkpoint_that_is_good(tmp_path):
    # lr 1e30 with a checkpoint at every step: the update after step 1 already breaks the weights
    overrides = ["optim.lr=1e30", "optim.dvae_lr=1e30", "checkpoint.every=1", "optim.grad_clip=null",
                 "optim.warmup_steps=0", "optim.dvae_warmup_steps=0"]  # fmt: skip
    res = _run(_args(tmp_path, "nan", *overrides))
    assert res.returncode == 1
    assert "Non-finite" in res.stderr and "stopping" in res.stderr, res.stderr[-2000:]
    run = tmp_path / "nan"
    if (run / "checkpoint.pt").exists():  # whatever is kept as checkpoint.pt is finite
        saved = torch.load(run / "checkpoint.pt", weights_only=True)
        assert non_finite({"model": saved["model"], "optimizer": saved["optimizer"]}) == []
        assert f"step {saved['step']}" in res.stderr
    else:
        assert "no checkpoint had been written yet" in res.stderr or "no earlier one" in res.stderr


@pytest.mark.slow
def test_a_new_run_never_lands_on_an_old_one(tmp_path):
    assert _run(_args(tmp_path, "run", "optim.max_steps=4", NO_REPORT)).returncode == 0
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    again = _run(_args(tmp_path, "run", "optim.max_steps=3", NO_REPORT))
    assert again.returncode != 0 and "already holds a run" in again.stderr and "overwrite=true" in again.stderr
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before  # untouched
    fresh = _run(_args(tmp_path, "run", "optim.max_steps=3", "overwrite=true", NO_REPORT))
    assert fresh.returncode == 0, fresh.stderr[-3000:]
    assert torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["step"] == 3
    steps = [
        int(line.split(",")[0])
        for line in (tmp_path / "run" / "logs" / "scalars" / "train" / "loss.csv").read_text().split()
    ]
    assert steps == [1, 2, 3]  # the old run's step-4 row is gone, not mixed in
    res = _run(_args(tmp_path, "typo", "resume=true"))
    assert (
        res.returncode != 0
        and "holds no checkpoint" in res.stderr
        and not (tmp_path / "typo" / "checkpoint.pt").exists()
    )


@pytest.mark.slow
def test_resume_is_exact_or_refused(tmp_path):
    const = "optim.lr_schedule=constant"
    assert _run(_args(tmp_path, "run", "optim.max_steps=5", const, NO_REPORT)).returncode == 0  # checkpoints at 3, 5
    for change, named in (
        ("optim.lr=0.01", "optim.lr"),
        ("seed=5", "seed 0 -> 5"),
        ("optim.batch_size=8", "optim.batch_size"),
    ):
        res = _run(_args(tmp_path, "run", "resume=true", const, change))
        assert res.returncode != 0 and "comes from another config" in res.stderr and named in res.stderr, (
            change,
            res.stderr[-1500:],
        )
    cosine = _run(_args(tmp_path, "run", "resume=true", "optim.max_steps=8", NO_REPORT))
    assert cosine.returncode != 0 and "optim.lr_schedule" in cosine.stderr
    # another env is refused before its data is collected; moved data (the same split) resumes
    res = _run(_args(tmp_path, "run", "resume=true", const, "env.train_episodes=3"))
    assert res.returncode != 0 and "env.train_episodes" in res.stderr
    assert not any(p.name.startswith("train-3x") for p in (tmp_path / "data").rglob("train-*"))
    shutil.copytree(tmp_path / "data", tmp_path / "moved")
    moved = [a if not a.startswith("env.data_root=") else f"env.data_root={tmp_path / 'moved'}"
             for a in _args(tmp_path, "run", "resume=true", const, "optim.max_steps=5", NO_REPORT)]  # fmt: skip
    res = _run(moved)
    assert res.returncode == 0 and "done: 5 steps" in res.stdout, res.stderr[-1500:]
    # a kill after step 5 was logged but before its checkpoint: the step-3 checkpoint is the latest
    run = tmp_path / "run"
    (run / "checkpoint.prev.pt").replace(run / "checkpoint.pt")
    res = _run(_args(tmp_path, "run", "resume=true", const, "env.workers=2", NO_REPORT))  # data fetched otherwise
    assert res.returncode == 0, res.stderr[-3000:]
    steps = [int(line.split(",")[0]) for line in (run / "logs" / "scalars" / "train" / "loss.csv").read_text().split()]
    assert steps == [1, 2, 3, 4, 5, 6]  # steps 4 and 5 ran twice but are logged once


def test_bad_config_and_missing_data(tmp_path):
    res = _run(_args(tmp_path, "x", "optim.learning_rate=1"))
    assert res.returncode != 0 and "learning_rate" in res.stderr
    res = _run(_args(tmp_path, "x", "env.collect=false", f"env.data_root={tmp_path / 'empty'}"))
    assert res.returncode != 0 and "env.collect=false" in res.stderr
    res = _run(_args(tmp_path, "x", "precision=fp8"))
    assert res.returncode != 0 and "precision='fp8' is not one of" in res.stderr


@pytest.mark.slow
def test_the_collect_hint_works_as_printed(tmp_path):

    args = _args(tmp_path, "run", "env.collect=false", "validation.final_eval=false")
    for split in ("train", "eval"):
        res = _run(args)
        assert res.returncode != 0 and f"No {split} dataset at" in res.stderr, res.stderr[-2000:]
        (hint,) = re.findall(r"Collect it with `([^`]+)`", res.stderr)
        cmd = shlex.split(hint)
        assert cmd[:2] == ["python", "recipes/collect.py"]
        done = preloaded.run([sys.executable, *cmd[1:]], capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
    res = _run(args)  # both splits are where train.py looks
    assert res.returncode == 0, res.stderr[-3000:]


def test_checkpoint_from_another_config(tmp_path):
    assert _run(_args(tmp_path, "run", "optim.max_steps=3", NO_REPORT)).returncode == 0
    res = _run(_args(tmp_path, "run", "resume=true", "model.num_slots=4", NO_REPORT))
    assert res.returncode != 0 and "comes from another config" in res.stderr


def test_ddp_two_processes_match_one(tmp_path):
    deterministic = [
        "model.slot_init=learned", "optim.gumbel_noise=false", "validation.every=0",
        "validation.final_eval=false", "optim.max_steps=3",
        "optim.codebook_coef=0",  # the codebook term is the entropy of the per-rank usage: not additive
    ]  # fmt: skip
    single = _run(_args(tmp_path, "single", *deterministic))
    assert single.returncode == 0, single.stderr[-3000:]
    with socket.socket() as sock:  # a free port for the rendezvous
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    launcher = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={port}"]
    ddp = _run(_args(tmp_path, "ddp", *deterministic), launcher=launcher)
    assert ddp.returncode == 0, ddp.stderr[-3000:]
    assert "data parallel: 2 ranks, 2 samples per rank" in ddp.stdout
    a, b = _final_params(tmp_path / "single"), _final_params(tmp_path / "ddp")
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-5, rtol=1e-4), k


def test_every_yaml_composes():

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    groups = {p.name: sorted(f.stem for f in p.glob("*.yaml")) for p in CONFIG.iterdir() if p.is_dir()}
    assert set(groups) == {"env", "model", "optim", "logger", "checkpoint", "validation", "experiment"}
    with initialize_config_dir(config_dir=str(CONFIG), version_base="1.3"):
        for group, options in groups.items():
            for option in options:
                cfg = compose("train", overrides=[f"{group}={option}"])
                package = LOGGER_PACKAGES.get(option) if group == "logger" else None
                if package is not None and importlib.util.find_spec(package) is None:
                    # a logger whose package is missing is refused up front, naming its extra
                    with pytest.raises(ImportError, match=rf"pip install -e \"\.\[{option}\]\""):
                        check_config(cfg)
                else:
                    check_config(cfg)
                OmegaConf.to_container(cfg, resolve=True)
        paper = compose("train", overrides=["experiment=paper", "env=trifinger_stack"])
        assert paper.optim.batch_size == 128 and paper.optim.epochs == 150 and paper.env.train_episodes == 1200
        quick = compose("train")  # the README's main job: COMPAS (small) on 2D Shapes at 20 px
        assert (quick.env.name, quick.model.preset, quick.optim.max_steps) == ("shapes", "small", 2800)
        binding = (quick.model.num_slots, quick.model.key_position, quick.model.fixed_keys, quick.model.slot_init)
        assert binding == (8, 0.0, True, "farthest")
        # the main job's binding settings belong to its model file: another model takes none of them
        cswm = compose("train", overrides=["model=cswm"])
        assert cswm.model.num_slots is None and cswm.model.fixed_keys is None and cswm.model.slot_init == "gaussian"
        assert (
            quick.env.eval_episodes >= 200
            and quick.validation.pool_size is None
            and quick.validation.ties == "pessimistic"
        )
        pong = compose("train", overrides=["experiment=pong_quick"])
        assert (pong.env.name, pong.model.preset, pong.optim.max_steps) == ("pong", "paper", 240)
        paper = compose("train", overrides=["experiment=paper"])  # the paper's settings, untouched
        assert (paper.env.name, paper.model.preset, paper.optim.codebook_coef, paper.optim.dvae_warmup_steps) == (
            "pong",
            "paper",
            0.0,
            0,
        )
        assert paper.optim.lr_schedule == "constant" and paper.model.position_std is None
        with pytest.raises(Exception, match="nonexistent"):
            compose("train", overrides=["optim.nonexistent=1"])


def test_trifinger_run_trains_the_reward_and_slot_dynamics_heads(tmp_path):
    args = _args(tmp_path, "tri", "model.dynamics=slots", "validation.every=0")
    args = [a for a in args if not a.startswith("env=")] + ["env=trifinger_push"]
    res = _run(args)
    assert res.returncode == 0, res.stderr[-3000:]
    logs = tmp_path / "tri" / "logs" / "scalars" / "train"
    for tag in ("loss_reward", "loss_slot_dynamics"):  # reward_coef defaults to 1 on TriFinger
        assert (logs / f"{tag}.csv").exists(), tag
    saved = torch.load(tmp_path / "tri" / "checkpoint.pt", weights_only=True)
    assert saved["model_config"]["dynamics"]["kind"] == "slots"
    assert any(k.startswith("module.0.dynamics.") for k in saved["model"])  # it steps with the head
    assert "| COMPAS (tiny) |" in res.stdout and "MSE" not in res.stdout  # scored without frames


def test_cswm_model_files_carry_their_own_optimisation():

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    with initialize_config_dir(config_dir=str(CONFIG), version_base="1.3"):
        for preset in ("cswm", "cswm_soft", "cswm_hard"):
            o = compose("train", overrides=[f"model={preset}", "experiment=paper"]).optim
            assert (o.batch_size, o.lr, o.warmup_steps, o.grad_clip, o.epochs) == (1024, 5e-4, 0, None, 100), preset
        o = compose("train", overrides=["experiment=paper"]).optim  # COMPAS keeps Table 7
        assert (o.batch_size, o.lr, o.warmup_steps) == (128, 1e-4, 30000)


@pytest.mark.parametrize(
    "override, message",
    [
        ("validation.pool_size=100", r"validation.pool_size=100 must lie in \[1, env.eval_episodes=2\]"),
        ("checkpoint.every=0", r"checkpoint.every must be >= 1; got 0"),
        ("logger.every=0", r"logger.every must be >= 1; got 0"),
        ("model.num_slots=0", r"model.num_slots must be >= 1"),
        ("validation.horizons=[1,200]", r"every horizon must lie in \[1, env.steps\) = \[1, 10\) \(bad: \[200\]\)"),
        ("model.image_size=30", r"image_size must be a multiple of 4 and at least 20"),
        ("model.image_size=20 model.preset=small model.num_slots=-2", r"model.num_slots must be >= 1"),
        # before: passed every check and failed at step tau_steps (set_tau(0.0))
        ("optim.tau_end=0", r"temperature schedule needs optim.tau_start > 0, optim.tau_end > 0"),
        ("model.slot_init=uniform", r"model.slot_init='uniform' is not one of \('gaussian', 'learned', 'farthest'\)"),
        ("model.position_std=-1", r"SlotEncoderConfig.position_std must be >= 0"),  # replace() re-checks
        ("env.action_repeat=4", r"env.action_repeat=4 is TriFinger's"),
        ("env.arms=true", r"env.arms=true draws TriFinger's arms; 'shapes' has none"),
        ("env.name=trifinger_push env.action_repeat=0", r"env.action_repeat must be >= 1; got 0"),
        ("env.policy=expert:0.5", r"Collection policy 'expert:0.5' is the TriFinger Push expert"),
        ("env.name=trifinger_push env.policy=greedy", r"Unknown collection policy 'greedy'"),
        ("env.name=trifinger_push env.policy=expert:2", r"Unknown collection policy 'expert:2'"),
        ("optim.split_codes_every=25 optim.dvae_warmup_steps=0", r"split_codes_every=25 splits codes in the dVAE"),
        ("optim.split_codes_min_error=-1", r"optim.split_codes_min_error must be >= 0"),
        ("optim.grad_clip=-1", r"optim.grad_clip must be > 0 .* or null to turn clipping off; got -1"),
        ("optim.dvae_lr=-0.001", r"optim.dvae_lr must be a finite number >= 0; got -0.001"),
        ("optim.lr=inf", r"optim.lr must be a finite number >= 0; got inf"),
        ("optim.max_steps=null optim.epochs=0", r"optim.epochs must be > 0 when optim.max_steps is null; got 0"),
        ("optim.warmup_steps=-5", r"optim.warmup_steps and optim.slot_decoder_warmup_steps must be >= 0"),
        ("optim.max_steps=2", r"the run's 2 steps .* end within the dVAE warm start, optim.dvae_warmup_steps=2"),
        ("optim.tau_end=inf", r"optim.tau_end=inf: every number of the config must be finite"),
        ("model.position_std=nan", r"model.position_std=nan: every number of the config must be finite"),
        ("optim.reward_coef=-1", r"optim.reward_coef=-1.0: loss coefficients must be >= 0"),
    ],
)
def test_config_errors_come_before_any_work(tmp_path, override, message):

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
    with initialize_config_dir(config_dir=str(CONFIG), version_base="1.3"):
        cfg = compose("train", overrides=[a for a in _args(tmp_path, "run") if "=" in a] + override.split())
    with pytest.raises(ValueError, match=message):
        check_config(cfg)  # recipes/train.py runs it first: no data collected, no run folder touched


def test_a_bad_config_fails_before_collecting(tmp_path):
    res = _run(_args(tmp_path, "run", "model.image_size=30"))
    assert res.returncode != 0 and "image_size must be a multiple of 4" in res.stderr
    assert not (tmp_path / "data").exists() and not (tmp_path / "run" / "checkpoint.pt").exists()
