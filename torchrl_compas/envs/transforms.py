"""Pixel preprocessing as TorchRL transforms, in torch (TorchRL's ``Resize`` needs torchvision)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, TensorSpec
from torchrl.envs.transforms import ObservationTransform

from torchrl_compas import keys as K


def crop_resize(
    frames: torch.Tensor,
    size: int,
    rows: tuple[int, int | None] = (0, None),
    cols: tuple[int, int | None] = (0, None),
    mode: str = "bicubic",
) -> torch.Tensor:
    """Crop channels-last frames and resize them to ``size x size``, channels first.

    Args:
        frames: ``uint8 [*, H, W, C]`` (as gym renders them).
        size: output side.
        rows, cols: crop ranges ``(start, stop)`` (``stop=None``: to the end).
        mode: ``torch.nn.functional.interpolate`` mode; bicubic and bilinear use antialiasing,
            so that thin objects (Pong's ball) survive the downscale.

    Returns:
        ``uint8 [*, C, size, size]``.
    """
    x = frames[..., rows[0] : rows[1], cols[0] : cols[1], :].movedim(-1, -3)
    lead = x.shape[:-3]
    x = x.reshape(-1, *x.shape[-3:]).float()
    antialias = mode in ("bilinear", "bicubic")
    x = F.interpolate(x, size=(size, size), mode=mode, align_corners=False if antialias else None, antialias=antialias)
    return x.round_().clamp_(0, 255).to(torch.uint8).reshape(*lead, x.shape[1], size, size)


class CropResize(ObservationTransform):
    """Crop, resize and move channels first: ``uint8 [*, H, W, C] -> uint8 [*, C, size, size]``.

    Args:
        size: output side.
        rows, cols: crop ranges ``(start, stop)``.
        mode: interpolation mode (``"bicubic"`` by default, antialiased).
        in_keys, out_keys: pixel keys (default ``"pixels"``, in place).
    """

    def __init__(
        self,
        size: int,
        rows: tuple[int, int | None] = (0, None),
        cols: tuple[int, int | None] = (0, None),
        mode: str = "bicubic",
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        in_keys = list(in_keys) if in_keys is not None else [K.PIXELS]
        super().__init__(in_keys=in_keys, out_keys=list(out_keys) if out_keys is not None else in_keys)
        self.size = size
        self.rows = rows
        self.cols = cols
        self.mode = mode

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return crop_resize(obs, self.size, self.rows, self.cols, self.mode)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            spec = observation_spec[in_key]
            channels = spec.shape[-1]
            observation_spec[out_key] = Bounded(
                0,
                255,
                shape=(*spec.shape[:-3], channels, self.size, self.size),
                dtype=torch.uint8,
                device=spec.device,
            )
        return observation_spec
