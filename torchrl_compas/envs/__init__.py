"""TorchRL environments with ``pixels uint8 [3, H, W]``: Pong, TriFinger Push/Stack, 2D Shapes."""

from __future__ import annotations

from typing import Any

from torchrl.envs import EnvBase

from torchrl_compas.envs.action_subspace import ActionSubspace
from torchrl_compas.envs.compas_env import COMPASEnv
from torchrl_compas.envs.pong import make_pong_env
from torchrl_compas.envs.shapes import Shapes2DEnv
from torchrl_compas.envs.sizes import check_image_size
from torchrl_compas.envs.trifinger import make_trifinger_env
from torchrl_compas.envs.world_model_env import TorchRLWorldModelEnv

ENV_NAMES = ("pong", "trifinger_push", "trifinger_stack", "shapes")
DEFAULT_IMAGE_SIZE = {"pong": 64, "trifinger_push": 96, "trifinger_stack": 96, "shapes": 64}
_TRIFINGER_LABELS = {1: "fingertip 0", 2: "fingertip 1", 3: "fingertip 2", 4: "cube 0", 5: "cube 1"}
LABEL_NAMES: dict[str, dict[int, str]] = {
    "pong": {1: "opponent paddle", 2: "agent paddle", 3: "ball"},
    "shapes": {1: "red square", 2: "green circle", 3: "blue triangle", 4: "yellow cross", 5: "magenta diamond"},
    "trifinger_push": {k: v for k, v in _TRIFINGER_LABELS.items() if k <= 4},
    "trifinger_stack": _TRIFINGER_LABELS,
}
"""What each id of an env's ``labels uint8 [H, W]`` map is (0 is the background everywhere)."""


def make_env(name: str, image_size: int | None = None, *, seed: int | None = None, **kwargs: Any) -> EnvBase:
    """Build one of the paper's environments by name.

    Args:
        name: ``"pong"``, ``"trifinger_push"``, ``"trifinger_stack"`` or ``"shapes"``.
        image_size: frame side (default: 64 for Pong and Shapes, 96 for TriFinger).
        seed: seeds the env when given.
        **kwargs: passed to :func:`make_pong_env`, :func:`make_trifinger_env` or
            :class:`Shapes2DEnv`.
    """
    if name not in ENV_NAMES:
        raise ValueError(f"Unknown env {name!r}; expected one of {ENV_NAMES}.")
    size = DEFAULT_IMAGE_SIZE[name] if image_size is None else image_size
    if name == "pong":
        return make_pong_env(size, seed=seed, **kwargs)
    if name == "shapes":
        return Shapes2DEnv(size, seed=seed, **kwargs)
    return make_trifinger_env(name.split("_")[1], size, seed=seed, **kwargs)


DISTINCT_RESET_FRAME = frozenset({"pong"})
"""Envs whose reset observation is unlike any later frame (ALE's Pong reset frame has an olive
background): pictures of an episode start one step later unless asked
(:func:`torchrl_compas.report.evaluation.episode_pictures`)."""

__all__ = [
    "ActionSubspace",
    "COMPASEnv",
    "DEFAULT_IMAGE_SIZE",
    "DISTINCT_RESET_FRAME",
    "ENV_NAMES",
    "LABEL_NAMES",
    "TorchRLWorldModelEnv",
    "check_image_size",
    "make_env",
]
