from __future__ import annotations

import json
import os
import shutil

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model
from torchrl_compas.data import CorruptDataset, collect_dataset, split_path
from torchrl_compas.data.integrity import file_sha256
from torchrl_compas.io.checkpoint import LATEST, load_checkpoint, save_checkpoint
from torchrl_compas.pretrained import save_pretrained
from torchrl_compas.training.config import check_split
from torchrl_compas.training.runs import (
    TRAINING,
    checkpoint_identity,
    claim_report_folder,
    claim_run_dir,
    is_export,
    load_run,
    load_trained,
    lock_run_dir,
    save_refitted_run,
)


def _run_folder(tmp_path, data_root):
    cfg = {"env": {"name": "shapes", "data_root": str(data_root), "train_episodes": 3, "eval_episodes": 3, "steps": 6,
                   "data_seed": 0}, "model": {"preset": "tiny", "image_size": 20}}  # fmt: skip
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"config": cfg, "model_config": {}, "model": {}}, run / "checkpoint.pt")
    return run


def test_load_run_follows_a_checkpoint_data_root_only_to_a_real_dataset(tmp_path):

    run = _run_folder(tmp_path, tmp_path / "nowhere")
    with pytest.raises(
        FileNotFoundError, match=r"eval split of run .* is not at .*nowhere/shapes-20px/eval-3x6-seed1.*--data-root"
    ):
        load_run(run)
    # a run folder that ships a poisoned dataset and points its checkpoint at it
    split = split_path(run / "data", "shapes", "eval", image_size=20, episodes=3, steps=6, seed=1)
    collect_dataset("shapes", split, episodes=3, steps=6, seed=1, image_size=20, progress=False)
    marker = tmp_path / "MARKER"
    data = TensorDict.load_memmap(split / "storage", allow_pickle=False).to_tensordict()
    data.set_non_tensor("note", _Marker(str(marker)))

    shutil.rmtree(split / "storage")
    data.memmap(split / "storage")
    with pytest.raises(CorruptDataset, match="Unexpected file"):
        load_run(run, data_root=str(run / "data"))
    assert not marker.exists()


def test_an_exported_folder_loads_like_a_run_with_the_split_its_training_json_names(tmp_path):
    """recipes/evaluate.py, compare.py, plan.py and fit_heads.py take an export where they take a
    run: its weights (no pickle), its training config and step, its eval split."""
    torch.manual_seed(0)
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(20)).eval()
    export = tmp_path / "export"
    save_pretrained(wm, export)
    with pytest.raises(FileNotFoundError, match=r"without training.json, which names its env and eval split"):
        load_run(export)  # weights and config alone are an export, but the recipes need to know its data
    cfg = json.loads(json.dumps(torch.load(_run_folder(tmp_path, tmp_path / "data") / "checkpoint.pt")["config"]))
    (export / TRAINING).write_text(json.dumps({"config": cfg, "step": 42, "train_seconds": 1.0, "command": "x"}))
    split = split_path(tmp_path / "data", "shapes", "eval", image_size=20, episodes=3, steps=6, seed=1)
    collect_dataset("shapes", split, episodes=3, steps=6, seed=1, image_size=20, progress=False)
    assert is_export(export) and not is_export(tmp_path / "run")
    loaded, dataset, got = load_run(export)
    assert got == cfg and dataset.num_episodes == 3
    for k, v in wm.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v), k
    assert checkpoint_identity(export) == {"step": 42, "sha256": file_sha256(export / "model.safetensors")}
    model, saved = load_trained(export)  # fit_heads: a checkpoint-like record to refit and save as a run
    assert saved["step"] == 42 and saved["config"] == cfg and saved["world_model"]["model"] == "compas"
    assert all(torch.equal(saved["model"][k], v) for k, v in wm.state_dict().items())
    shutil.rmtree(split)  # a missing eval split is collected on request: the episodes the run names
    with pytest.raises(FileNotFoundError, match="collect it with --collect"):
        load_run(export)
    _, again, _ = load_run(export, collect=True)
    assert torch.equal(again.data["pixels"], dataset.data["pixels"])
    (export / TRAINING).write_text("{}")
    with pytest.raises(ValueError, match=r"training.json.* holds no training config"):
        load_run(export)
    with pytest.raises(FileNotFoundError, match=r"no exported model .* a folder of recipes/export.py"):
        load_trained(tmp_path / "empty")


def test_a_training_never_lands_in_an_export_folder(tmp_path):
    export = tmp_path / "export"
    save_pretrained(make_compas_world_model(COMPASConfig.tiny(), OneHot(6)), export)
    for overwrite in (False, True):  # not even overwrite=true deletes an export
        with pytest.raises(FileExistsError, match=r"holds an exported model \(model.safetensors, config.json\)"):
            claim_run_dir(export, resume=False, overwrite=overwrite)
    assert (export / "model.safetensors").is_file()


class _Marker:
    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_save_refitted_run_keeps_the_run_but_its_optimiser_and_writes_the_new_weights(tmp_path):

    run, out = tmp_path / "run", tmp_path / "out"
    run.mkdir()
    (run / "config.yaml").write_text("env: {name: shapes}\n")
    save_checkpoint(run / LATEST, {"model": {"w": torch.zeros(2)}, "optimizer": {"x": 1}, "scheduler": {},
                                   "rng": {}, "step": 7, "command": "python recipes/train.py"})  # fmt: skip
    net = nn.Linear(2, 1)
    save_refitted_run(run, out, net, command="python recipes/fit_heads.py run")
    saved = load_checkpoint(out / LATEST)
    assert set(saved) == {"model", "step", "command"} and saved["step"] == 7
    assert torch.equal(saved["model"]["weight"], net.weight.detach())
    # training's command is one string (recipes/train.py), each refit appends one
    assert saved["command"] == ["python recipes/train.py", "python recipes/fit_heads.py run"]
    assert (out / "config.yaml").read_text() == "env: {name: shapes}\n"
    save_refitted_run(out, tmp_path / "again", net, command="python recipes/fit_heads.py out")
    assert load_checkpoint(tmp_path / "again" / LATEST)["command"][1:] == [
        "python recipes/fit_heads.py run", "python recipes/fit_heads.py out"]  # fmt: skip
    save_refitted_run(run, tmp_path / "out2", net)  # no command: the run's commands as they were
    assert load_checkpoint(tmp_path / "out2" / LATEST)["command"] == "python recipes/train.py"


def test_a_run_folder_is_locked_while_a_training_holds_it(tmp_path):
    held = lock_run_dir(tmp_path / "run")
    with pytest.raises(
        RuntimeError, match=rf"Another process \(pid {os.getpid()}\) is running in .*run.* \(it holds .lock\)"
    ):
        lock_run_dir(tmp_path / "run")
    held.close()  # the process ends (or is killed): the lock goes with it
    lock_run_dir(tmp_path / "run").close()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "linked").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(RuntimeError, match="is a symbolic link"):
        lock_run_dir(tmp_path / "linked")


@pytest.mark.parametrize(
    ("episodes", "seed", "message"),
    [(3, 5, r"seed 5 \(the config wants 1\)"), (2, 1, r"episodes 2 \(the config wants 3\)")],
)
def test_load_run_refuses_a_split_that_is_not_the_one_its_name_says(tmp_path, episodes, seed, message):
    """Other episodes (another seed) or fewer of them copied under the run's split name are refused,
    not evaluated as that split."""
    run = _run_folder(tmp_path, tmp_path / "data")
    split = split_path(tmp_path / "data", "shapes", "eval", image_size=20, episodes=3, steps=6, seed=1)
    collect_dataset("shapes", split, episodes=episodes, steps=6, seed=seed, image_size=20, progress=False)
    with pytest.raises(ValueError, match=r"eval split at .* is not the one its name and the config say.*" + message):
        load_run(run)


def test_a_run_killed_before_its_first_checkpoint_is_told_to_start_again_by_both_messages(tmp_path):
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    (run / "config.yaml").write_text("seed: 0\n")
    with pytest.raises(FileExistsError, match="stopped before its first checkpoint.*overwrite=true") as fresh:
        claim_run_dir(run, resume=False, overwrite=False)
    assert "resume=true" not in str(fresh.value)
    with pytest.raises(FileNotFoundError, match="stopped before its first checkpoint.*overwrite=true instead"):
        claim_run_dir(run, resume=True, overwrite=False)
    claim_run_dir(run, resume=False, overwrite=True)  # what both say works
    assert not (run / "config.yaml").exists() and not (run / "logs").exists()


def test_load_run_refuses_eval_frames_changed_after_collection(tmp_path):
    run = _run_folder(tmp_path, tmp_path / "data")
    split = split_path(tmp_path / "data", "shapes", "eval", image_size=20, episodes=3, steps=6, seed=1)
    collect_dataset("shapes", split, episodes=3, steps=6, seed=1, image_size=20, progress=False)
    frames = next((split / "storage").rglob("pixels.memmap"))
    data = bytearray(frames.read_bytes())
    data[100] ^= 0xFF  # one flipped byte
    frames.write_bytes(bytes(data))
    with pytest.raises(CorruptDataset, match="checksum|SHA-256|sha256"):
        load_run(run)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"episodes": 2}, r"episodes 2 \(the config wants 3\)"),  # a train split edited to fewer episodes
        ({"image_size": 32}, r"image_size 32 \(the config wants 20\)"),
        ({"policy": "expert"}, r"policy 'expert' \(the config wants 'random'\)"),
        ({"env_kwargs": {"action_repeat": 4}}, r"env_kwargs \{'action_repeat': 4\} \(the config wants \{\}\)"),
        ({"env": "pong"}, r"env 'pong' \(the config wants 'shapes'\)"),
        # 18 frames collect in one process whatever env.workers says; two would draw other episodes
        ({"workers": 2}, r"workers 2 \(the config wants 1\).*collect\.py .*--workers 1 --overwrite"),
    ],
)
def test_a_split_collected_otherwise_is_refused_under_the_configs_name(tmp_path, edit, message):
    cfg = {"env": {"name": "shapes", "data_root": "data", "train_episodes": 3, "eval_episodes": 3, "steps": 6,
                   "data_seed": 0, "workers": 2}, "model": {"preset": "tiny", "image_size": 20}}  # fmt: skip
    good = {"env": "shapes", "image_size": 20, "policy": "random", "env_kwargs": {}, "episodes": 3, "steps": 6,
            "seed": 0, "workers": 1}  # fmt: skip
    check_split(cfg, "train", good, "data/shapes-20px/train-3x6-seed0")
    with pytest.raises(ValueError, match=r"train split at .* is not the one its name and the config say.*" + message):
        check_split(cfg, "train", {**good, **edit}, "data/shapes-20px/train-3x6-seed0")


def test_a_report_folder_is_never_a_runs_or_an_exports_and_never_overwritten_unasked(tmp_path):
    for name in ("checkpoint.pt", "model.safetensors", "training.json"):
        folder = tmp_path / name.split(".")[0]
        folder.mkdir()
        (folder / name).write_bytes(b"")
        with pytest.raises(FileExistsError, match=rf"holds a run or an exported model \({name}\)"):
            claim_report_folder(folder, ("plan.md",), overwrite=True)
    out = tmp_path / "plans"
    assert claim_report_folder(out, ("plan.md", "plan.json"), overwrite=False) == out  # nothing there yet
    out.mkdir()
    (out / "plan.json").write_text("{}")
    with pytest.raises(FileExistsError, match=r"already holds a report \(plan\.json\): pass --overwrite"):
        claim_report_folder(out, ("plan.md", "plan.json"), overwrite=False)
    claim_report_folder(out, ("plan.md", "plan.json"), overwrite=True)


def test_overwrite_removes_the_reports_later_recipes_added_and_links_are_refused(tmp_path):
    run = tmp_path / "run"
    (run / "plans").mkdir(parents=True)
    (run / "plans" / "plan.md").write_text("plan.py's report")
    (run / "heads.json").write_text("{}")  # fit_heads.py's
    (run / "checkpoint.pt").write_bytes(b"")
    claim_run_dir(run, resume=False, overwrite=True)
    assert sorted(p.name for p in run.iterdir()) == []
    outside = tmp_path / "precious.log"
    outside.write_text("keep")
    (run / "train.log").symlink_to(outside)
    for resume, overwrite in ((False, False), (False, True), (True, False)):
        with pytest.raises(FileExistsError, match=r"holds symbolic links where a run writes its files \(train\.log\)"):
            claim_run_dir(run, resume=resume, overwrite=overwrite)
    assert outside.read_text() == "keep"


def test_a_refit_with_non_finite_weights_writes_nothing(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    save_checkpoint(run / LATEST, {"model": {}, "step": 7, "command": "python recipes/train.py"})
    net = nn.Linear(2, 1)
    with torch.no_grad():
        net.bias.fill_(float("inf"))
    with pytest.raises(ValueError, match=r"non-finite weights \(bias\): '.*out' is not written"):
        save_refitted_run(run, tmp_path / "out", net)
    assert not (tmp_path / "out").exists()
