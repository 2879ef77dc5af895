"""Atari Pong with the COMPAS paper's preprocessing (docs/design.md, "Environments")."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torchrl.data import Bounded
from torchrl.envs import GymEnv

from torchrl_compas import keys as K
from torchrl_compas.envs.init_flag import InitFlag
from torchrl_compas.envs.sizes import check_image_size
from torchrl_compas.envs.transforms import crop_resize

PONG_ID = "ALE/Pong-v5"
PONG_ROWS = (35, 190)
"""Rows of the 210x160 frame kept by the paper protocol (the score and borders are cut)."""
PONG_COLORS = torch.tensor([[213, 130, 74], [92, 186, 92], [236, 236, 236]], dtype=torch.uint8)
"""The objects' colours in ALE's frames, in label order: opponent paddle (left), agent paddle
(right), ball (the walls, the only other white, lie outside :data:`PONG_ROWS`)."""
_COLOR_CODES = (PONG_COLORS.to(torch.int32) * torch.tensor([1 << 16, 1 << 8, 1], dtype=torch.int32)).sum(1)
LABEL_COVERAGE = 0.2
"""A pixel of the resized label map takes an object's id when the object covers at least this
share of its area in the original frame (the ball is 2 x 4 pixels there, about 1 x 2 at 64 px)."""


def pong_labels(frame: torch.Tensor, size: int, rows: tuple[int, int] = PONG_ROWS) -> torch.Tensor:
    """The object label map of a raw ALE frame: ``uint8 [210, 160, 3]`` -> ``uint8 [size, size]``
    (0 background, 1 opponent paddle, 2 agent paddle, 3 ball), cropped to ``rows`` and resized
    like the pixels. Objects are found by their exact colour (:data:`PONG_COLORS`); each pixel
    of the resized map takes the object that covers most of its area, when that is at least
    :data:`LABEL_COVERAGE`.

    Examples:
        >>> frame = torch.zeros(210, 160, 3, dtype=torch.uint8)
        >>> frame[100:104, 80:82] = PONG_COLORS[2]  # the ball
        >>> labels = pong_labels(frame, 64)
        >>> labels.unique().tolist(), int((labels == 3).sum()) > 0
        ([0, 3], True)
    """
    crop = frame[rows[0] : rows[1]].to(torch.int32)
    code = (crop[..., 0] << 16) | (crop[..., 1] << 8) | crop[..., 2]  # one int per colour, [h, w]
    masks = (code == _COLOR_CODES.view(-1, 1, 1)).float()  # [3, h, w]
    cover = torch.nn.functional.interpolate(masks.unsqueeze(0), size=(size, size), mode="area")[0]  # [3, S, S]
    best, which = cover.max(0)
    return torch.where(best >= LABEL_COVERAGE, which + 1, 0).to(torch.uint8)


class PongEnv(InitFlag, GymEnv):
    """``ALE/Pong-v5`` with ``pixels uint8 [3, S, S]``: rows 35:190, bicubic resize in torch;
    ``labels uint8 [S, S]`` (0 background, 1 opponent paddle, 2 agent paddle, 3 ball:
    :func:`pong_labels`); ``is_init`` as an ``InitTracker`` would add it
    (:class:`~torchrl_compas.envs.init_flag.InitFlag`).

    The preprocessing runs inside the env's observation reader rather than as a
    ``TransformedEnv`` layer: the same frames (:func:`crop_resize`), a third less TorchRL
    overhead per step, which is most of the cost of collecting Pong.

    Args:
        image_size: output side.
        frame_skip: emulator frames per action, through TorchRL's ``frame_skip`` (which hands it
            to ALE; gymnasium's own ``frameskip`` would be overwritten).
        **kwargs: passed to ``GymEnv``.
    """

    def __init__(self, image_size: int = 64, frame_skip: int = 8, **kwargs: Any) -> None:
        self.image_size = image_size
        super().__init__(PONG_ID, frame_skip=frame_skip, repeat_action_probability=0.0, **kwargs)

    def _make_specs(self, env, batch_size=None) -> None:
        super()._make_specs(env, batch_size=batch_size)
        s = self.image_size
        self.observation_spec[K.PIXELS] = Bounded(0, 255, shape=(3, s, s), dtype=torch.uint8, device=self.device)
        self.observation_spec["labels"] = Bounded(0, 3, shape=(s, s), dtype=torch.uint8, device=self.device)

    def read_obs(self, observations) -> dict[str, Any]:
        frame = torch.from_numpy(np.ascontiguousarray(observations))  # [210, 160, 3]
        return {
            K.PIXELS: crop_resize(frame, self.image_size, PONG_ROWS).to(self.device),
            "labels": pong_labels(frame, self.image_size).to(self.device),
        }


def make_pong_env(
    image_size: int = 64,
    frame_skip: int = 8,
    *,
    seed: int | None = None,
    device: str = "cpu",
    max_episode_steps: int | None = None,
) -> PongEnv:
    """``ALE/Pong-v5`` as a TorchRL env with ``pixels uint8 [3, image_size, image_size]``.

    The paper protocol: frame skip 8 through TorchRL's ``frame_skip``, sticky actions off, rows
    35:190, bicubic resize in torch, one RGB frame, one-hot actions of size 6. Needs the
    ``atari`` extra (``gymnasium``, ``ale-py``; the ROM ships with ``ale-py``).

    Args:
        image_size: output side (64 in the paper).
        frame_skip: emulator frames per action (8 in the paper).
        seed: seeds the emulator when given.
        device: env device.
        max_episode_steps: truncate episodes after this many steps (gymnasium's ``TimeLimit``,
            cheaper than a ``StepCounter`` transform).
    """
    check_image_size("pong", image_size)
    if not isinstance(frame_skip, int) or frame_skip < 1:
        raise ValueError(f"frame_skip must be an int >= 1; got {frame_skip!r}.")
    try:
        extra = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
        env = PongEnv(image_size, frame_skip, device=device, **extra)
    except (ImportError, ModuleNotFoundError) as err:
        raise ImportError(
            f"Could not build {PONG_ID} ({err}). Install the Atari extra: pip install 'torchrl-compas[atari]'."
        ) from err
    if seed is not None:
        env.set_seed(seed)
    return env
