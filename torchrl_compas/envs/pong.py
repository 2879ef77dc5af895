"""Atari Pong with the COMPAS paper's preprocessing (DESIGN section 4)."""

from __future__ import annotations

from torchrl.envs import EnvBase, TransformedEnv

from torchrl_compas.envs.transforms import CropResize

PONG_ID = "ALE/Pong-v5"
PONG_ROWS = (35, 190)
"""Rows of the 210x160 frame kept by the paper protocol (the score and borders are cut)."""


def make_pong_env(
    image_size: int = 64,
    frame_skip: int = 8,
    *,
    seed: int | None = None,
    device: str = "cpu",
) -> EnvBase:
    """``ALE/Pong-v5`` as a TorchRL env with ``pixels uint8 [3, image_size, image_size]``.

    The paper protocol: frame skip 8 through TorchRL's ``frame_skip`` (gymnasium's ``frameskip``
    would be overwritten by it), sticky actions off, rows 35:190, bicubic resize in torch, one RGB
    frame, one-hot actions of size 6. Needs the ``atari`` extra (``gymnasium``, ``ale-py``; the
    ROM ships with ``ale-py``).

    Args:
        image_size: output side (64 in the paper).
        frame_skip: emulator frames per action (8 in the paper).
        seed: seeds the emulator when given.
        device: env device.
    """
    if not isinstance(image_size, int) or image_size <= 0 or image_size % 4:
        raise ValueError(
            f"image_size must be a positive multiple of 4 (the dVAE downsamples by 4); got {image_size!r}."
        )
    if not isinstance(frame_skip, int) or frame_skip < 1:
        raise ValueError(f"frame_skip must be an int >= 1; got {frame_skip!r}.")
    try:
        from torchrl.envs import GymEnv
    except ImportError as err:  # pragma: no cover - torchrl always has GymEnv
        raise ImportError("make_pong_env needs torchrl's GymEnv") from err
    try:
        base = GymEnv(PONG_ID, frame_skip=frame_skip, repeat_action_probability=0.0, device=device)
    except Exception as err:  # gymnasium / ale-py missing or broken
        raise ImportError(
            f"Could not build {PONG_ID} ({err}). Install the Atari extra: pip install 'torchrl-compas[atari]'."
        ) from err
    env = TransformedEnv(base, CropResize(image_size, rows=PONG_ROWS))
    if seed is not None:
        env.set_seed(seed)
    return env
