from __future__ import annotations

import json
import shutil

import pytest
import torch
import torchrl
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule
from torchrl.data import OneHot

from torchrl_compas import COMPASConfig, COMPASLoss, make_compas_world_model
from torchrl_compas.config import TokenizerConfig
from torchrl_compas.data import collect, collect_dataset, load_dataset
from torchrl_compas.data.cli import main
from torchrl_compas.envs.shapes import Shapes2DEnv
from torchrl_compas.envs.trifinger import TriFingerEnv
from torchrl_compas.envs.trifinger_expert import PushExpert
from torchrl_compas.training.config import check_split, collect_hint, dataset_path

pytest.importorskip("ale_py")
pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def shapes_ds(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "shapes"
    collect_dataset("shapes", path, episodes=6, steps=12, seed=0, image_size=32, progress=False)
    return path


def test_writes_exactly_episodes_times_steps(shapes_ds):
    ds = load_dataset(shapes_ds, horizon=1, batch_size=4)
    assert len(ds) == 72 and ds.data.shape[0] == 72
    assert torch.equal(ds.data["episode"], torch.arange(6).repeat_interleave(12))
    assert torch.equal(ds.data["step"], torch.arange(12).repeat(6))
    assert ds.data["pixels"].dtype == torch.uint8 and ds.data["pixels"].shape[1:] == (3, 32, 32)
    meta = json.loads((shapes_ds / "metadata.json").read_text())
    assert meta["complete"] and meta["episodes"] == 6 and meta["steps"] == 12 and meta["env"] == "shapes"
    assert meta["seed"] == 0 and "torchrl" in meta["versions"] and meta["dropped_episodes"] == 0
    assert meta["policy"] == "random" and "is_init" not in ds.data.keys()  # the env's flag is not stored


class _AlwaysMoveObjectOneUp(torch.nn.Module):
    def forward(self, positions: torch.Tensor) -> torch.Tensor:  # action 4: object 1, direction 0
        return torch.nn.functional.one_hot(torch.full(positions.shape[:-2], 4), 20).bool()


def test_a_given_policy_collects_the_data(tmp_path):
    """A policy replaces the random actions: every stored action is its action, and the metadata names it."""

    policy = TensorDictModule(_AlwaysMoveObjectOneUp(), in_keys=["positions"], out_keys=["action"])
    path = collect_dataset("shapes", tmp_path / "up", episodes=2, steps=5, seed=0, image_size=20, progress=False,
                           policy=policy)  # fmt: skip
    ds = load_dataset(path)
    assert (ds.data["action"].float().argmax(-1) == 4).all()
    assert json.loads((path / "metadata.json").read_text())["policy"] == "TensorDictModule"


def test_a_disk_too_small_for_the_dataset_is_an_error_before_the_storage_is_written(tmp_path, monkeypatch):
    """A memory-mapped storage on a full disk dies of a bus error: the collector checks the free
    space against the storage's size (known from its first episode) and stops with both sizes."""
    real = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(collect.shutil, "disk_usage", lambda path: real._replace(free=1000))
    with pytest.raises(OSError, match=r"Not enough free disk .* needs about 0\.\d MB and 0\.0 MB are free"):
        collect_dataset("shapes", tmp_path / "d", episodes=50, steps=10, image_size=20, seed=0, progress=False)
    assert not (tmp_path / "d").exists()  # nothing left behind


def test_rows_follow_the_env_dynamics(shapes_ds):
    """pixels[t + 1] is the frame after action[t] (so ("next", "pixels")[t] == pixels[t + 1])."""
    ds = load_dataset(shapes_ds)
    env = Shapes2DEnv(32)
    for e in range(3):
        ep = ds.episode(e)
        for t in range(11):
            moved = env.move(ep["positions"][t], int(ep["action"][t].float().argmax()))
            assert torch.equal(moved, ep["positions"][t + 1])
            assert torch.equal(env.render_positions(ep["positions"][t + 1]), ep["pixels"][t + 1])


def test_slices_never_cross_episodes(shapes_ds):
    ds = load_dataset(shapes_ds, horizon=4, batch_size=16)
    for _ in range(20):
        s = ds.sample()
        assert s.batch_size == (16, 5)
        assert (s["episode"] == s["episode"][:, :1]).all()
        assert (s["step"][:, 1:] - s["step"][:, :-1] == 1).all()
    tr = ds.sample_transitions()
    assert tr.batch_size == (16, 4)
    assert torch.equal(tr["next", "pixels"][:, :-1], tr["pixels"][:, 1:])
    for b in range(16):
        ep, st = int(tr["episode"][b, 0]), int(tr["step"][b, 0])
        assert torch.equal(tr["next", "pixels"][b, 0], ds.episode(ep)["pixels"][st + 1])


def test_a_raw_buffer_sample_feeds_the_loss(shapes_ds):
    """``ds.buffer.sample()`` is a batch of transitions (TorchRL's replay-buffer transform), the
    frame after each one its next row; COMPASLoss takes it as it is."""

    ds = load_dataset(shapes_ds, horizon=2, batch_size=8)
    batch = ds.buffer.sample()
    assert batch.batch_size == (16,) and {"pixels", "action", ("next", "pixels")} <= set(batch.keys(True, True))
    for b in range(16):
        ep, st = int(batch["episode"][b]), int(batch["step"][b])
        assert torch.equal(batch["next", "pixels"][b], ds.episode(ep)["pixels"][st + 1])
        assert torch.equal(batch["action"][b], ds.episode(ep)["action"][st].float())
    cfg = COMPASConfig.tiny()
    cfg.tokenizer = TokenizerConfig(image_size=32, vocab_size=32, hidden=16)
    out = COMPASLoss(make_compas_world_model(cfg, OneHot(20)))(batch)
    assert torch.isfinite(out["loss_next_tokens"])


def test_same_seed_same_dataset(tmp_path, shapes_ds):
    again = collect_dataset("shapes", tmp_path / "again", episodes=6, steps=12, seed=0, image_size=32, progress=False)
    other = collect_dataset("shapes", tmp_path / "other", episodes=6, steps=12, seed=1, image_size=32, progress=False)
    a, b, c = (load_dataset(p).data for p in (shapes_ds, again, other))
    assert torch.equal(a["pixels"], b["pixels"]) and torch.equal(a["action"], b["action"])
    assert not torch.equal(a["pixels"], c["pixels"])


def test_trifinger_rows_carry_labels_and_poses(tmp_path):
    path = collect_dataset("trifinger_stack", tmp_path / "tf", episodes=2, steps=5, seed=0, progress=False)
    ep = load_dataset(path).episode(1)
    assert ep["labels"].shape == (5, 96, 96) and ep["object_poses"].shape == (5, 2, 7)
    assert ep["fingertip_positions"].shape == (5, 3, 3) and ep["action"].shape == (5, 9)


def test_an_expert_split_at_four_periods_per_action_is_named_by_both_and_holds_them(tmp_path):
    """``recipes/collect.py --action-repeat 4 --policy expert:0`` writes the folder train.py's
    config with ``env.action_repeat=4 env.policy=expert:0`` reads (named by both), records both,
    stores the expert's own actions (epsilon 0), and each step closes most of a free fingertip's
    gap to its target (about 83% in four periods; 36% in one)."""
    env = {"name": "trifinger_push", "data_root": str(tmp_path), "train_episodes": 2, "eval_episodes": 2,
           "steps": 6, "data_seed": 0, "action_repeat": 4, "policy": "expert:0"}  # fmt: skip
    cfg = OmegaConf.create({"env": env, "model": {"image_size": 32, "preset": "small"}})
    argv = collect_hint(cfg, "eval").split()[2:]
    assert "--action-repeat 4 --policy expert:0" in collect_hint(cfg, "eval")
    main([*argv, "--workers", "2"])
    path = dataset_path(cfg, "eval")
    assert path.name == "eval-2x6-seed1-repeat4-expert0"
    meta = json.loads((path / "metadata.json").read_text())
    assert meta["env_kwargs"] == {"action_repeat": 4} and meta["policy"] == "expert:0" and meta["workers"] == 1
    data = load_dataset(path).data
    assert torch.equal(PushExpert()(data.select(*PushExpert().in_keys).clone())["action"], data["action"])
    probe = TriFingerEnv("push", image_size=32, labels=False)
    for e in range(2):
        rows = data[data["episode"] == e]
        targets = torch.stack([torch.from_numpy(probe.targets_from_action(a.numpy())) for a in rows["action"]])
        targets = targets.reshape(-1, 3, 3)[:-1].float()
        # fingertips 1 and 2 rise out of the way unhindered (0 may be pushing the cube)
        before = (rows["fingertip_positions"][:-1, 1:] - targets[:, 1:]).norm(dim=-1)
        after = (rows["fingertip_positions"][1:, 1:] - targets[:, 1:]).norm(dim=-1)
        moving = before > 0.02
        assert moving.any() and (after[moving] < 0.35 * before[moving]).all(), (before, after)


def test_a_split_with_drawn_arms_is_named_and_checked_by_them(tmp_path):
    """``env.arms=true`` (``recipes/collect.py --arms``) names its own folder, records
    ``{"arms": true}`` as the env's arguments, and a config without arms refuses that data."""
    env = {"name": "trifinger_stack", "data_root": str(tmp_path), "train_episodes": 1, "eval_episodes": 1,
           "steps": 3, "data_seed": 0, "arms": True, "workers": 1}  # fmt: skip
    cfg = OmegaConf.create({"env": env, "model": {"image_size": 16, "preset": "small"}})
    assert collect_hint(cfg, "eval").endswith("--arms --workers 1")
    main(collect_hint(cfg, "eval").split()[2:])
    path = dataset_path(cfg, "eval")
    assert path.name == "eval-1x3-seed1-arms"
    meta = json.loads((path / "metadata.json").read_text())
    assert meta["env_kwargs"] == {"arms": True}
    check_split(cfg, "eval", meta, path)
    plain = OmegaConf.merge(cfg, {"env": {"arms": False}})
    with pytest.raises(ValueError, match="env_kwargs"):
        check_split(plain, "eval", meta, path)
    with pytest.raises(SystemExit):
        main(["--env", "shapes", "--arms", "--root", str(tmp_path), "--episodes", "1", "--steps", "2"])


def test_two_workers(tmp_path, monkeypatch):
    # a training at threads=1 that collects its data first, in a process whose thread pool torchrl
    # found at 4 (its shutdown raises the threads towards that, by the worker count)
    monkeypatch.setattr(torchrl, "_THREAD_POOL_INIT", 4)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        path = collect_dataset(
            "shapes", tmp_path / "mw", episodes=4, steps=10, seed=0, image_size=32, workers=2, progress=False
        )
        assert torch.get_num_threads() == 1  # the collector's workers do not leave their threads here
    finally:
        torch.set_num_threads(threads)
    ds = load_dataset(path)
    assert torch.equal(ds.data["step"], torch.arange(10).repeat(4))
    env = Shapes2DEnv(32)
    for e in range(4):
        ep = ds.episode(e)
        for t in range(9):
            assert torch.equal(
                env.move(ep["positions"][t], int(ep["action"][t].float().argmax())), ep["positions"][t + 1]
            )


def test_never_overwrites_without_asking(tmp_path, shapes_ds):
    with pytest.raises(FileExistsError, match=r"already holds data; pass overwrite=True"):
        collect_dataset("shapes", shapes_ds, episodes=1, steps=5, progress=False)
    path = collect_dataset("shapes", tmp_path / "x", episodes=1, steps=5, progress=False, image_size=32)
    collect_dataset("shapes", path, episodes=2, steps=5, progress=False, image_size=32, overwrite=True)
    assert len(load_dataset(path)) == 10


def test_bad_input(tmp_path, shapes_ds):
    with pytest.raises(ValueError, match=r"Unknown env 'pacman'"):
        collect_dataset("pacman", tmp_path / "p", episodes=1)
    with pytest.raises(ValueError, match=r"image_size must be a multiple of 4 and at least 20.*got 30"):
        collect_dataset("shapes", tmp_path / "s", episodes=1, steps=5, image_size=30, progress=False)
    with pytest.raises(FileNotFoundError, match=r"No dataset at .*collect_dataset"):
        load_dataset(tmp_path / "nothing")
    with pytest.raises(ValueError, match=r"collected on 'shapes', not 'pong'"):
        load_dataset(shapes_ds, env="pong")
    with pytest.raises(ValueError, match=r"do not fit in episodes of 12 steps"):
        load_dataset(shapes_ds, horizon=12)


def test_incomplete_and_corrupt_folders(tmp_path):
    path = collect_dataset("shapes", tmp_path / "c", episodes=2, steps=5, progress=False, image_size=32)
    meta = json.loads((path / "metadata.json").read_text())
    (path / "metadata.json").write_text(json.dumps({**meta, "complete": False}))
    with pytest.raises(ValueError, match=r"is incomplete .*overwrite=True"):
        load_dataset(path)
    (path / "metadata.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"Corrupt .*metadata.json"):
        load_dataset(path)
    (path / "metadata.json").write_text(json.dumps(meta))
    for f in (path / "storage").glob("pixels*"):
        f.unlink()
    with pytest.raises(ValueError, match=r"Missing .*pixels.memmap"):
        load_dataset(path)


class _DiesSometimes(Shapes2DEnv):
    """Shapes whose episodes terminate when object 0 reaches the top row (a random walk)."""

    def _step(self, tensordict):
        out = super()._step(tensordict)
        if int(out["positions"][0, 0]) == 0:
            out["terminated"] = torch.ones(1, dtype=torch.bool)
            out["done"] = torch.ones(1, dtype=torch.bool)
        return out


def _dies_sometimes():
    return _DiesSometimes(32, seed=0)


def test_any_env_and_short_episodes_are_dropped(tmp_path):
    path = collect_dataset(_dies_sometimes, tmp_path / "d", episodes=5, steps=15, seed=0, progress=False)
    ds = load_dataset(path, env="_dies_sometimes")
    meta = ds.metadata
    assert meta["dropped_episodes"] > 0 and meta["episodes"] == 5
    assert not ds.data["next", "terminated"].any()  # every stored episode ran its full length
    assert torch.equal(ds.data["step"], torch.arange(15).repeat(5))
    for e in range(5):
        ep = ds.episode(e)
        for t in range(14):
            moved = Shapes2DEnv(32).move(ep["positions"][t], int(ep["action"][t].float().argmax()))
            assert torch.equal(moved, ep["positions"][t + 1])


def test_writing_into_a_loaded_dataset_never_changes_its_files(shapes_ds):
    """The storage is mapped copy-on-write: an in-place edit through the public API changes this
    process's tensors only, and the files (and so every later load) keep what was collected."""
    files = sorted((shapes_ds / "storage").rglob("*.memmap"))
    before = {f: f.read_bytes() for f in files}
    ds = load_dataset(shapes_ds)
    pixels = ds.data["pixels"]
    old = int(pixels[0, 0, 0, 0])
    pixels[0, 0, 0, 0] = (old + 1) % 256
    assert int(ds.data["pixels"][0, 0, 0, 0]) == (old + 1) % 256  # the process's copy changed
    ds.episode(1)["pixels"].zero_()
    assert {f: f.read_bytes() for f in files} == before
    assert int(load_dataset(shapes_ds).data["pixels"][0, 0, 0, 0]) == old
