"""Random-policy datasets collected by TorchRL collectors into on-disk replay buffers.

A dataset folder holds ``storage/`` (a ``LazyMemmapStorage``: one row per step) and
``metadata.json``. Rows: ``pixels uint8 [3, H, W]``, ``action [A]``, ``("next", "reward")``,
``("next", "done" | "terminated" | "truncated")``, ``episode`` and ``step`` ids, plus the env's
ground truth (TriFinger: ``labels``, ``object_poses``, ``fingertip_positions``; Shapes:
``positions``). Next frames are not stored: within an episode ``("next", "pixels")[t]`` is
``pixels[t + 1]``, which is what the loader hands out.
"""

from __future__ import annotations

import functools
import importlib.metadata
import logging
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyMemmapStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase, StepCounter, TransformedEnv
from tqdm.auto import tqdm

from torchrl_compas.data.format import FORMAT_VERSION, STORAGE, write_metadata
from torchrl_compas.data.integrity import checksums
from torchrl_compas.envs import DEFAULT_IMAGE_SIZE, ENV_NAMES, make_env
from torchrl_compas.envs.trifinger_expert import collection_policy

logger = logging.getLogger(__name__)

PREPROCESSING = {
    "pong": {
        "id": "ALE/Pong-v5",
        "frame_skip": 8,
        "repeat_action_probability": 0.0,
        "crop_rows": [35, 190],
        "resize": "bicubic, antialiased, torch",
    },
    "trifinger_push": {"task": "push", "control_dt": 0.04, "action": "absolute fingertip targets in [-1, 1]"},
    "trifinger_stack": {"task": "stack", "control_dt": 0.04, "action": "absolute fingertip targets in [-1, 1]"},
    "shapes": {"grid": 5, "objects": 5, "actions": 20},
}


def _make_collection_env(
    name: str, image_size: int, steps: int, env_kwargs: dict[str, Any], worker_process: bool = False
):
    """The env of one collector worker, its episodes truncated at ``steps`` by the env itself
    (gymnasium's ``TimeLimit``, or ``Shapes2DEnv(max_steps=...)``): a ``StepCounter`` layer costs
    Pong collection a fifth of its speed."""
    if worker_process:  # one core per worker: no intra-op threads fighting the other workers
        torch.set_num_threads(1)
        if name.startswith("trifinger"):
            os.environ.setdefault("LP_NUM_THREADS", "1")  # Mesa's llvmpipe, before the renderer
    limit = {"max_steps": steps} if name == "shapes" else {"max_episode_steps": steps}
    return make_env(name, image_size, **limit, **env_kwargs)


def _make_custom_env(factory: Callable[[], EnvBase], steps: int, worker_process: bool = False) -> EnvBase:
    """Any TorchRL env with pixels, its episodes truncated at ``steps`` by a ``StepCounter``."""
    if worker_process:
        torch.set_num_threads(1)
    return TransformedEnv(factory(), StepCounter(max_steps=steps))


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("torchrl-compas", "torch", "torchrl", "tensordict", "gymnasium", "ale-py", "mujoco", "numpy"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def _episode_rows(batch: TensorDictBase, steps: int) -> list[TensorDictBase]:
    """Split a collector batch ``[W, T]`` (or ``[T]``) into the rows of each trajectory, in order."""
    if batch.ndim == 1:
        batch = batch.unsqueeze(0)
    pieces = []
    for w in range(batch.shape[0]):
        rows = batch[w]
        traj = rows.get(("collector", "traj_ids"))
        cuts = (torch.nonzero(traj[1:] != traj[:-1]).flatten() + 1).tolist()
        for a, b in zip([0, *cuts], [*cuts, rows.shape[0]], strict=True):
            pieces.append(rows[a:b])
    return pieces


def env_options(action_repeat: int, arms: bool = False) -> dict[str, Any]:
    """The env-constructor arguments of an action repeat and of drawn arms: ``{"action_repeat":
    N}`` when N is not 1, ``{"arms": True}`` when asked, else none (every env takes the defaults;
    only TriFinger takes others)."""
    kwargs: dict[str, Any] = {"action_repeat": int(action_repeat)} if int(action_repeat) != 1 else {}
    return {**kwargs, "arms": True} if arms else kwargs


def collection_setup(
    env: str,
    image_size: int,
    *,
    action_repeat: int = 1,
    policy: str = "random",
    workers: int = 1,
    arms: bool = False,
) -> dict[str, Any]:
    """:func:`collect_dataset`'s ``env_kwargs``, ``policy`` and ``workers`` from the names that
    configs (``env.action_repeat``, ``env.policy``, ``env.arms``) and ``recipes/collect.py`` use.

    A policy other than ``"random"`` is built by
    :func:`~torchrl_compas.envs.trifinger_expert.collection_policy` on the env's action spec and
    collects in one process, where its random draws come from the seeded generator.
    """
    kwargs = env_options(action_repeat, arms)
    if policy == "random":
        return {"env_kwargs": kwargs, "policy": None, "workers": workers}
    probe = make_env(env, image_size, **kwargs)
    try:
        module = collection_policy(policy, env, probe.action_spec)
    finally:
        probe.close()
    return {"env_kwargs": kwargs, "policy": module, "workers": 1}


def check_free_space(path: Path, needed: int, margin: float = 1.05) -> None:
    """Raise ``OSError`` naming both sizes when the disk of ``path`` has less than ``needed`` bytes
    (times ``margin``) free: the storage is a set of memory-mapped files, and writing into one on
    a full disk kills the process with a bus error instead of an exception."""
    free = shutil.disk_usage(path).free
    if free < needed * margin:
        raise OSError(
            f"Not enough free disk for the dataset at {str(path)!r}: it needs about {needed / 2**20:.1f} MB and "
            f"{free / 2**20:.1f} MB are free. Free some space or collect elsewhere (recipes/collect.py --root, "
            f"train.py env.data_root)."
        )


def collect_dataset(
    env: str | Callable[[], EnvBase],
    path: str | Path,
    *,
    episodes: int,
    steps: int = 100,
    seed: int = 0,
    image_size: int | None = None,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    policy: Callable[[TensorDictBase], TensorDictBase] | None = None,
) -> Path:
    """Collect ``episodes`` random-policy episodes of ``steps`` steps into a dataset folder.

    Args:
        env: ``"pong"``, ``"trifinger_push"``, ``"trifinger_stack"`` or ``"shapes"``, or a
            picklable function returning any TorchRL env with ``pixels`` (truncated at ``steps`` by a
            ``StepCounter``; ``image_size`` and ``env_kwargs`` are then not used).
        path: dataset folder (created).
        episodes: complete episodes to store.
        steps: steps per episode; episodes that end earlier are dropped (and counted).
        seed: seeds the envs and the random policy.
        image_size: frame side (env default when None).
        workers: collector processes (``MultiSyncCollector`` when > 1).
        overwrite: replace a folder that already holds data.
        progress: show a progress bar with frames/s.
        env_kwargs: extra arguments of the env constructor.
        policy: the collector's policy instead of uniform random actions (the paper's datasets
            are random), e.g. a scripted expert mixed with random actions
            (:func:`~torchrl_compas.envs.trifinger_expert.collection_policy`); its ``name`` (else
            its class name) goes to the metadata. With ``workers > 1`` it must pickle.

    Returns:
        the dataset folder.
    """
    custom = callable(env)
    if not custom and env not in ENV_NAMES:
        raise ValueError(f"Unknown env {env!r}; expected one of {ENV_NAMES} or a function returning an env.")
    for name, value in (("episodes", episodes), ("steps", steps), ("workers", workers)):
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int; got {value!r}.")
    path = Path(path)
    if path.exists() and any(path.iterdir()):
        if not overwrite:
            raise FileExistsError(
                f"Dataset folder {str(path)!r} already holds data; pass overwrite=True (recipes/collect.py "
                f"--overwrite, train.py env.overwrite=true) to replace it, or choose another folder."
            )
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    name = getattr(env, "__name__", type(env).__name__) if custom else env
    size = None if custom else DEFAULT_IMAGE_SIZE[env] if image_size is None else image_size
    env_kwargs = dict(env_kwargs or {})
    metadata: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "env": name,
        "image_size": size,
        "preprocessing": {} if custom else PREPROCESSING[env],
        "env_kwargs": env_kwargs,
        "seed": seed,
        "policy": "random" if policy is None else str(getattr(policy, "name", type(policy).__name__)),
        "episodes": episodes,
        "steps": steps,
        "dropped_episodes": 0,
        "workers": workers,
        "versions": _versions(),
        "complete": False,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    write_metadata(path, metadata)
    try:
        if custom:
            make = functools.partial(_make_custom_env, env, steps, workers > 1)
        else:
            make = functools.partial(_make_collection_env, env, size, steps, env_kwargs, workers > 1)
        torch.manual_seed(seed)  # the random policy (or a policy's own draws) of a single-process collector
        # A batch holds up to 10 episodes per worker (fewer transfers between processes); episodes
        # cut short shift the later ones, which the trajectory bookkeeping below handles.
        per_worker = min(10, -(-episodes // workers))
        frames_per_batch = steps * workers * per_worker
        common = {"policy": policy, "frames_per_batch": frames_per_batch, "total_frames": -1}
        # TorchRL's multi-process collector sets this process's intra-op threads itself, and on
        # shutdown raises them by its worker count (torchrl 0.14: 1 + 2 workers -> 2 here), so a
        # training that collects its data first would go on with threads it was not given
        threads = torch.get_num_threads()
        if workers > 1:
            collector = MultiSyncCollector([make] * workers, cat_results="stack", **common)
        else:
            collector = Collector(make, **common)
        collector.set_seed(seed)

        storage = LazyMemmapStorage(episodes * steps, scratch_dir=path / STORAGE, auto_cleanup=False)
        buffer = TensorDictReplayBuffer(storage=storage)
        pending: dict[tuple[int, int], list[TensorDictBase]] = {}
        written = dropped = 0
        bar = None
        if progress:
            bar = tqdm(
                total=episodes * steps, unit="frame", desc=f"collect {name}", dynamic_ncols=True, mininterval=1.0
            )
        t0 = time.perf_counter()
        t_first = None  # worker start-up ends with the first batch
        try:
            for batch in collector:
                if t_first is None:
                    t_first = time.perf_counter() - t0
                batch = batch.cpu()
                for rows in _episode_rows(batch, steps):
                    key = (id(collector), int(rows.get(("collector", "traj_ids"))[0]))
                    chunks = pending.setdefault(key, [])
                    chunks.append(rows)
                    length = sum(c.shape[0] for c in chunks)
                    done = bool(rows.get(("next", "done"))[-1].any())
                    if not done:
                        continue
                    del pending[key]
                    if length != steps or bool(torch.cat([c.get(("next", "terminated")) for c in chunks]).any()):
                        dropped += 1
                        continue
                    if written < episodes:
                        ep = _clean(torch.cat(chunks), written, steps)
                        if written == 0:  # the storage's size is known from its first rows
                            check_free_space(path, ep.bytes() * episodes)  # every episode as large
                        buffer.extend(ep)
                        written += 1
                        if bar is not None:
                            bar.update(steps)
                if written >= episodes:
                    break
        finally:
            collector.shutdown()
            torch.set_num_threads(threads)
            if bar is not None:
                bar.close()
        metadata.update(
            dropped_episodes=dropped,
            checksums=checksums(path / STORAGE),  # verified by load_dataset(verify=True), collect.py --verify
            complete=True,
            seconds=round(time.perf_counter() - t0, 2),
            first_batch_seconds=round(t_first or 0.0, 2),
            first_batch_frames=frames_per_batch,
            finished=time.strftime("%Y-%m-%dT%H:%M:%S"),
        )
        write_metadata(path, metadata)
    except BaseException:
        # a collection that fails (a bad image size, an env error, Ctrl-C) leaves no folder behind
        # whose "incomplete" error would hide the real cause at the next run
        shutil.rmtree(path, ignore_errors=True)
        raise
    logger.info("collected %d episodes of %s into %s (%d dropped)", episodes, name, path, dropped)
    return path


def _clean(ep: TensorDictBase, episode: int, steps: int) -> TensorDictBase:
    """Keep what a dataset row stores; add ``episode`` and ``step`` ids."""
    out = ep.exclude("collector", "done", "terminated", "truncated", "is_init", "step_count", ("next", "step_count"))
    nxt = out.get("next")
    out.set("next", nxt.select("reward", "done", "terminated", "truncated", strict=False))
    out.set("episode", torch.full((steps,), episode, dtype=torch.long))
    out.set("step", torch.arange(steps))
    return out
