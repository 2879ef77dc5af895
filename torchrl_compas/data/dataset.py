"""Load a dataset folder written by :func:`~torchrl_compas.data.collect_dataset`."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import ReplayBuffer, SliceSampler, TensorDictReplayBuffer, TensorStorage
from torchrl.envs.transforms import Transform

from torchrl_compas import keys as K
from torchrl_compas.data.format import FORMAT_VERSION, METADATA, STORAGE
from torchrl_compas.data.integrity import CorruptDataset, check_storage, verify_checksums
from torchrl_compas.envs import LABEL_NAMES


class COMPASDataset:
    """A collected dataset: a replay buffer of consecutive-step slices, and whole episodes.

    Args:
        data: the stored rows ``[episodes * steps]`` (memory-mapped).
        metadata: the folder's ``metadata.json``.
        horizon: slices hold ``horizon + 1`` consecutive steps of one episode.
        batch_size: slices per :meth:`sample`.

    Attributes:
        buffer: a TorchRL ``ReplayBuffer`` whose ``sample()`` returns ``[batch_size * horizon]``
            transitions (``pixels``, ``action``, ``("next", "pixels")``, ``("next", "reward")``)
            that ``COMPASLoss`` takes as they are: a ``SliceSampler`` (``traj_key="episode"``,
            strict length: slices never cross an episode boundary) and the
            :class:`SlicesToTransitions` transform.
        slices: the same rows as a ``TensorDictReplayBuffer`` of raw slices
            (``[batch_size * (horizon + 1)]`` rows per ``sample()``; :meth:`sample` reshapes them).
    """

    def __init__(
        self, data: TensorDictBase, metadata: dict[str, Any], horizon: int = 1, batch_size: int = 32, name: str = ""
    ) -> None:
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1; got {horizon!r}.")
        if horizon + 1 > metadata["steps"]:
            raise ValueError(f"horizon + 1 = {horizon + 1} steps do not fit in episodes of {metadata['steps']} steps.")
        self.data = data
        self.metadata = metadata
        self.name = name  # the split, relative to its data root (load_dataset: "ENV-SIZEpx/SPLIT-...")
        self.horizon = horizon
        self.batch_size = batch_size
        self.steps = int(metadata["steps"])
        self.num_episodes = int(metadata["episodes"])
        storage = TensorStorage(data)
        rows = batch_size * (horizon + 1)
        self.slices = TensorDictReplayBuffer(
            storage=storage,
            sampler=SliceSampler(slice_len=horizon + 1, traj_key="episode", strict_length=True),
            batch_size=rows,
        )
        self.buffer = ReplayBuffer(
            storage=storage,
            sampler=SliceSampler(slice_len=horizon + 1, traj_key="episode", strict_length=True),
            batch_size=rows,
            transform=SlicesToTransitions(horizon + 1),
        )

    @property
    def env(self) -> str:
        return self.metadata["env"]

    @property
    def object_names(self) -> dict[int, str] | None:
        """What each id of the ``labels`` map is (:data:`~torchrl_compas.envs.LABEL_NAMES`), or
        None for an env without one."""
        return LABEL_NAMES.get(self.env)

    def __len__(self) -> int:
        return self.num_episodes * self.steps

    def episode(self, i: int) -> TensorDictBase:
        """Rows of episode ``i`` as a tensordict ``[steps]``."""
        if not 0 <= i < self.num_episodes:
            raise IndexError(f"episode {i} out of range [0, {self.num_episodes}).")
        return self.data[i * self.steps : (i + 1) * self.steps]

    def episodes(self) -> TensorDictBase:
        """All episodes as a tensordict ``[episodes, steps]`` (memory-mapped, no copy)."""
        return self.data.reshape(self.num_episodes, self.steps)

    def sample(self) -> TensorDictBase:
        """``batch_size`` random slices as a tensordict ``[B, horizon + 1]``."""
        return self.slices.sample().reshape(self.batch_size, self.horizon + 1)

    def sample_transitions(self) -> TensorDictBase:
        """``[B, horizon]`` transitions with ``pixels``, ``action`` and ``("next", "pixels")``
        (frame t+1 taken from the next row of the same episode), ready for ``COMPASLoss``."""
        return to_transitions(self.sample())


class SlicesToTransitions(Transform):
    """A replay-buffer transform: sampled rows ``[S * slice_len]`` (consecutive slices of one
    episode each, as a ``SliceSampler`` draws them) -> transitions ``[S * (slice_len - 1)]``
    (:func:`to_transitions`). For a ``ReplayBuffer``: a ``TensorDictReplayBuffer`` writes sampling
    metadata back into the batch and refuses a transform that changes its size."""

    def __init__(self, slice_len: int) -> None:
        super().__init__()
        if slice_len < 2:
            raise ValueError(f"slice_len must be >= 2 (a transition needs two frames); got {slice_len}.")
        self.slice_len = slice_len

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        rows = tensordict.shape[0]
        if rows % self.slice_len:
            raise ValueError(f"{rows} sampled rows do not split into slices of {self.slice_len}.")
        return to_transitions(tensordict.reshape(rows // self.slice_len, self.slice_len)).reshape(-1)


def to_transitions(slices: TensorDictBase) -> TensorDictBase:
    """Slices ``[*, T + 1]`` of consecutive steps to transitions ``[*, T]``: ``pixels`` and
    ``action`` of steps 0..T-1, ``("next", "pixels")`` and ``("next", "reward")`` of the same
    transitions (the frame of steps 1..T)."""
    pixels = slices.get(K.PIXELS)
    action = slices.get(K.ACTION)
    out = TensorDict(
        {
            K.PIXELS: pixels[..., :-1, :, :, :],
            K.ACTION: action[..., :-1, :].float(),
            (K.NEXT, K.PIXELS): pixels[..., 1:, :, :, :],
            (K.NEXT, "reward"): slices.get((K.NEXT, "reward"))[..., :-1, :],
            "episode": slices.get("episode")[..., :-1],
            "step": slices.get("step")[..., :-1],
        },
        batch_size=[*slices.batch_size[:-1], slices.batch_size[-1] - 1],
    )
    return out


def load_dataset(
    path: str | Path, horizon: int = 1, *, batch_size: int = 32, env: str | None = None, verify: bool = False
) -> COMPASDataset:
    """Open a dataset folder.

    Nothing in the folder is unpickled: the storage must hold tensor files only, each of the
    size its shape and dtype declare, and ``metadata.json`` must agree with it (rows, episode
    and step ids, image size).

    Args:
        path: the folder given to :func:`collect_dataset`.
        horizon: slices of ``horizon + 1`` consecutive steps (1: (t, t+1) pairs).
        batch_size: slices per sample.
        env: when given, the env the dataset must come from (e.g. the training config's).
        verify: also check every storage file against the SHA-256 recorded at collection
            (reads the whole dataset once).

    Raises:
        FileNotFoundError: no dataset there.
        ValueError: an incomplete or corrupt folder (:class:`CorruptDataset`), or a dataset of
            another env.
    """
    path = Path(path)
    meta_path = path / METADATA
    again = (
        "Collect it again (collect_dataset(..., overwrite=True), recipes/collect.py --overwrite, "
        "or train.py env.overwrite=true)"
    )
    if not meta_path.exists():
        raise FileNotFoundError(
            f"No dataset at {str(path)!r} (no {METADATA}). Collect one with "
            f"collect_dataset(...) or python recipes/collect.py."
        )
    try:
        metadata = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise CorruptDataset(f"Corrupt {meta_path}: {err}. {again}.") from err
    if not isinstance(metadata, dict) or not metadata.get("complete", False):
        raise CorruptDataset(f"The dataset at {str(path)!r} is incomplete (its collection did not finish). {again}.")
    if metadata.get("format_version") != FORMAT_VERSION:
        raise CorruptDataset(
            f"The dataset at {str(path)!r} has format version {metadata.get('format_version')!r}; this "
            f"version of torchrl_compas reads {FORMAT_VERSION}. {again}."
        )
    if env is not None and metadata["env"] != env:
        raise ValueError(
            f"The dataset at {str(path)!r} was collected on {metadata['env']!r}, not {env!r}. Point the "
            f"config at a {env!r} dataset, or collect one."
        )
    check_storage(path / STORAGE)  # only tensor files, none truncated: before anything is mapped
    if verify:
        verify_checksums(path / STORAGE, metadata.get("checksums"))
    try:
        with _private_mappings():  # the files stay as collected, whatever is done to the tensors
            data = TensorDict.load_memmap(path / STORAGE, allow_pickle=False)
    except Exception as err:
        raise CorruptDataset(f"Corrupt storage in {str(path / STORAGE)!r} ({err}). {again}.") from err
    _check_against_metadata(path, data, metadata, again)
    n = int(metadata["episodes"]) * int(metadata["steps"])
    name = f"{path.parent.name}/{path.name}"  # names the split on any machine (no absolute path)
    return COMPASDataset(data[:n], metadata, horizon=horizon, batch_size=batch_size, name=name)


@contextmanager
def _private_mappings() -> Iterator[None]:
    """Within the block, tensordict maps memmap files privately (copy-on-write): an in-place write
    to a loaded dataset's tensors (``ds.episode(0)["pixels"][0] = 0``) changes this process's
    copy, never the file on disk. tensordict 0.14 maps a file shared whenever the file is
    writable (``tensordict.memmap._is_writable``) and has no read-only option; the mapping stays
    lazy either way (pages are read when touched)."""
    memmap = sys.modules["tensordict.memmap"]  # the module, not tensordict.memmap the function
    writable = memmap._is_writable
    memmap._is_writable = lambda filename: False
    try:
        yield
    finally:
        memmap._is_writable = writable


def _check_against_metadata(path: Path, data: TensorDictBase, metadata: dict[str, Any], again: str) -> None:
    """``metadata.json`` must describe the storage: enough rows, episode/step ids in order, and
    frames of the recorded image size."""
    where = str(path / STORAGE)
    try:
        episodes, steps = int(metadata["episodes"]), int(metadata["steps"])
    except (KeyError, TypeError, ValueError) as err:
        raise CorruptDataset(f"{path / METADATA} lacks a valid episodes/steps entry ({err}). {again}.") from err
    n = episodes * steps
    missing = [k for k in ("episode", "step", K.PIXELS, K.ACTION) if k not in data.keys()]
    if missing:
        raise CorruptDataset(f"Corrupt storage in {where!r}: no {missing} entries. {again}.")
    if data.shape[0] < n:
        raise CorruptDataset(
            f"Corrupt storage in {where!r}: {data.shape[0]} rows for {n} expected ({episodes} x {steps}). {again}."
        )
    ids = data.get("episode")[:n].as_subclass(torch.Tensor)
    if not torch.equal(ids, torch.arange(episodes).repeat_interleave(steps)) or not torch.equal(
        data.get("step")[:n].as_subclass(torch.Tensor), torch.arange(steps).repeat(episodes)
    ):
        raise CorruptDataset(
            f"The storage in {where!r} does not hold {episodes} episodes of {steps} steps in order, as "
            f"{METADATA} says (edited metadata, or storage from another dataset?). {again}."
        )
    size = metadata.get("image_size")
    if size is not None and tuple(data.get(K.PIXELS).shape[-2:]) != (int(size), int(size)):
        raise CorruptDataset(
            f"{METADATA} in {str(path)!r} says image_size {size}, but the stored frames are "
            f"{list(data.get(K.PIXELS).shape[-2:])}. {again}."
        )
