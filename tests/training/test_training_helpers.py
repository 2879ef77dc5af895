from __future__ import annotations

import importlib.util
import random
import sys

import numpy as np
import pytest
import torch
from torchrl.data import OneHot

from tests import preloaded
from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.io import checkpoint as ckpt
from torchrl_compas.training.config import check_logger_backend
from torchrl_compas.training.helpers import make_optimizer, native_bf16
from torchrl_compas.training.schedules import cosine_tau, linear_warmup


def test_schedules():
    assert cosine_tau(0) == 1.0 and cosine_tau(30_000) == pytest.approx(0.1) and cosine_tau(10**6) == pytest.approx(0.1)
    assert cosine_tau(15_000) == pytest.approx(0.55)
    taus = [cosine_tau(s, 1.0, 0.1, 100) for s in range(101)]
    assert all(a >= b for a, b in zip(taus, taus[1:], strict=False))
    assert [linear_warmup(s, 4) for s in range(5)] == [0.25, 0.5, 0.75, 1.0, 1.0]


def test_optimizer_groups_and_warmup():
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))

    class Optim:
        dvae_lr, lr, warmup_steps = 3e-4, 1e-4, 10

    opt, sched = make_optimizer(wm, Optim)
    dvae, rest = opt.param_groups
    assert {id(p) for p in dvae["params"]} == {id(p) for p in wm.tokenizer.parameters()}
    assert len(dvae["params"]) + len(rest["params"]) == len(list(wm.parameters()))
    assert dvae["lr"] == pytest.approx(3e-4) and rest["lr"] == pytest.approx(1e-5)  # warmup step 0
    for _ in range(9):
        opt.step()
        sched.step()
    assert dvae["lr"] == pytest.approx(3e-4) and rest["lr"] == pytest.approx(1e-4)


def test_freeze_dvae_anneals_its_rate_over_the_warm_start_then_stops_it():
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))

    class Optim:
        dvae_lr, lr, warmup_steps, dvae_warmup_steps, lr_schedule, freeze_dvae = 1e-3, 1e-4, 0, 4, "cosine", True

    opt, sched = make_optimizer(wm, Optim, total_steps=100)
    rates = []
    for _ in range(6):
        rates.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert rates == pytest.approx([1e-3, 1e-3 * (1 + 2**-0.5) / 2, 5e-4, 1e-3 * (1 - 2**-0.5) / 2, 0.0, 0.0])
    assert opt.param_groups[1]["lr"] > 0  # the rest trains on
    Optim.dvae_warmup_steps = 0
    with pytest.raises(ValueError, match="dvae_warmup_steps > 0"):
        make_optimizer(wm, Optim, total_steps=100)


def test_checkpoint_round_trip_is_weights_only(tmp_path):
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    random.seed(3)
    np.random.seed(3)
    torch.manual_seed(3)
    state = {"model": wm.state_dict(), "step": 7, "rng": ckpt.rng_state(), "config": {"a": [1, 2.0, None, "x"]}}
    path = ckpt.save_checkpoint(tmp_path / "c.pt", state)
    expected = (random.random(), np.random.rand(), torch.rand(1))
    loaded = torch.load(path, weights_only=True)  # no arbitrary unpickling
    assert loaded["step"] == 7 and loaded["config"] == {"a": [1, 2.0, None, "x"]}
    ckpt.set_rng_state(loaded["rng"])
    assert (random.random(), np.random.rand()) == expected[:2] and torch.equal(torch.rand(1), expected[2])
    wm2 = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    wm2.load_state_dict(ckpt.load_checkpoint(path)["model"])
    assert all(torch.equal(a, b) for a, b in zip(wm.state_dict().values(), wm2.state_dict().values(), strict=True))


def test_a_kill_during_a_write_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    path = ckpt.save_checkpoint(tmp_path / "c.pt", {"step": 1})

    def dies_half_way(obj, f, *args, **kwargs):
        with open(f, "wb") as fh:
            fh.write(b"partial")
        raise KeyboardInterrupt("killed during the write")

    monkeypatch.setattr(torch, "save", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save_checkpoint(path, {"step": 2})
    assert ckpt.load_checkpoint(path)["step"] == 1
    with pytest.raises(FileNotFoundError, match="No checkpoint at"):
        ckpt.load_checkpoint(tmp_path / "missing.pt")


def test_a_full_disk_names_the_file_and_keeps_the_old_checkpoint(tmp_path):
    # the disk fills up: a per-process file-size limit (SIGXFSZ ignored, so writes fail with EFBIG)
    script = f"""
import resource, signal, torch
from torchrl_compas.io import checkpoint as ckpt
ckpt.save_checkpoint({str(tmp_path / "c.pt")!r}, {{"step": 1}})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
try:
    ckpt.save_checkpoint({str(tmp_path / "c.pt")!r}, {{"step": 2, "w": torch.zeros(100000)}}, keep_previous=True)
except OSError as err:
    print("ERROR", err)
"""
    res = preloaded.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert "ERROR Could not write the checkpoint" in res.stdout, res.stdout + res.stderr
    assert "needs about 0.4 MB" in res.stdout and "MB are free on that disk" in res.stdout
    assert ckpt.load_checkpoint(tmp_path / "c.pt")["step"] == 1
    assert not (tmp_path / "c.pt.tmp").exists() and not (tmp_path / ckpt.PREVIOUS).exists()


def test_keep_previous_and_non_finite():
    state = {
        "model": {"w": torch.ones(2)},
        "optimizer": {"state": {3: {"exp_avg_sq": torch.tensor([1.0, float("inf")])}}},
    }
    assert ckpt.non_finite(state) == ["optimizer.state.3.exp_avg_sq"]
    assert ckpt.non_finite({"model": {"w": torch.ones(2)}, "step": 3, "ids": torch.arange(3)}) == []
    assert ckpt.state_bytes(state) == 16


def test_save_keeps_one_previous_checkpoint(tmp_path):
    path = tmp_path / "checkpoint.pt"
    for step in (1, 2, 3):
        ckpt.save_checkpoint(path, {"step": step}, keep_previous=True)
    assert ckpt.load_checkpoint(path)["step"] == 3 and ckpt.load_checkpoint(tmp_path / ckpt.PREVIOUS)["step"] == 2


def test_a_missing_logger_package_names_its_extra(monkeypatch):

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a))
    with pytest.raises(
        ImportError, match=r"logger.backend=wandb needs the 'wandb' package.*pip install -e \"\.\[wandb\]\""
    ):
        check_logger_backend("wandb")
    check_logger_backend("csv")  # needs nothing


def test_bf16_is_native_on_gpus_and_only_on_cpus_with_bf16_units(monkeypatch):
    assert native_bf16("cuda")  # no GPU needed: only the device type is read
    for avx512_bf16, amx, native in ((False, False, False), (True, False, True), (False, True, True)):
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda v=amx: v)
        assert native_bf16("cpu") is native and native_bf16(torch.device("cpu")) is native
