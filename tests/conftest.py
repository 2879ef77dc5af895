from __future__ import annotations

import os

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot

from torchrl_compas import COMPASConfig, make_compas_world_model

_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
if _WORKERS > 1:  # pytest -n N: the cores shared out, in this worker and in the commands it starts
    _threads = max(1, (os.cpu_count() or 1) // _WORKERS)
    torch.set_num_threads(_threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(_threads))


def pytest_collection_modifyitems(config, items):
    """Under ``pytest -n N`` the longest tests start first (the learning check, then the other
    ``slow`` ones), so that no worker is left with a long test at the end; the order within each
    group is kept."""
    if _WORKERS > 1:
        items.sort(key=lambda item: (item.path.name != "test_learning.py", item.get_closest_marker("slow") is None))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def cfg() -> COMPASConfig:
    return COMPASConfig.tiny()


@pytest.fixture
def world_model(cfg):
    return make_compas_world_model(cfg, OneHot(6))


def make_batch(cfg: COMPASConfig, batch_shape=(4,), action_size: int = 6, discrete: bool = True, seed=0):
    """Random transitions: uint8 frames t and t+1 (different), one-hot or continuous actions."""
    g = torch.Generator().manual_seed(seed)
    s = cfg.tokenizer.image_size

    def frames():  # one random colour per 4x4 patch, so that patches (tokens) differ
        low = torch.randint(0, 256, (*batch_shape, 3, s // 4, s // 4), dtype=torch.uint8, generator=g)
        return low.repeat_interleave(4, -1).repeat_interleave(4, -2)

    px, nxt = frames(), frames()
    if discrete:
        idx = torch.randint(0, action_size, batch_shape, generator=g)
        action = torch.nn.functional.one_hot(idx, action_size).float()
    else:
        action = torch.rand(*batch_shape, action_size, generator=g) * 2 - 1
    return TensorDict({"pixels": px, "action": action, ("next", "pixels"): nxt}, batch_size=list(batch_shape))


@pytest.fixture
def continuous_spec():
    return Bounded(-1.0, 1.0, shape=(9,))


def sharpen(world_model) -> None:
    """Larger transformer weights than the init (std 0.02), so that logits depend visibly on the
    slots and the action."""
    with torch.no_grad():
        for p in world_model.transformer.parameters():
            p.add_(torch.randn_like(p) * 0.1)
