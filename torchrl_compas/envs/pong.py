"""Atari Pong with the COMPAS paper's preprocessing (DESIGN section 4)."""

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


class PongEnv(InitFlag, GymEnv):
    """``ALE/Pong-v5`` with ``pixels uint8 [3, S, S]``: rows 35:190, bicubic resize in torch;
    ``is_init`` as an ``InitTracker`` would add it (:class:`~torchrl_compas.envs.init_flag.InitFlag`).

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

    def read_obs(self, observations) -> dict[str, Any]:
        frame = torch.from_numpy(np.ascontiguousarray(observations))  # [210, 160, 3]
        return {K.PIXELS: crop_resize(frame, self.image_size, PONG_ROWS).to(self.device)}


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
