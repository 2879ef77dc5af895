"""Input checks at the library boundary: errors name the bad value, what was expected and the fix."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey


def get_key(td: TensorDictBase, key: NestedKey, what: str) -> torch.Tensor:
    """``td.get(key)`` with a ``KeyError`` that names the missing key, its role and the keys present."""
    value = td.get(key, None)
    if value is None:
        present = sorted(str(k) for k in td.keys(include_nested=True, leaves_only=True))
        raise KeyError(
            f"Missing key {key!r} ({what}) in the input tensordict; present keys: {present}. "
            f"Add it, or point the module at another key (key arguments of the factory, or "
            f"set_keys on the loss)."
        )
    return value


def check_pixels(pixels: torch.Tensor, image_size: int, channels: int = 3, name: str = "pixels") -> torch.Tensor:
    """Validate frames and return them as float in ``[0, 1]``.

    Args:
        pixels: ``[*, C, H, W]``, ``uint8`` (0..255) or floating point in ``[0, 1]``.
        image_size: expected ``H = W``.
        channels: expected ``C``.

    Returns:
        float ``[*, C, H, W]`` in ``[0, 1]`` (``float32`` unless the input is another float type).
    """
    expected = f"[*, {channels}, {image_size}, {image_size}]"
    if not isinstance(pixels, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape {expected}; got {type(pixels).__name__}.")
    shape = list(pixels.shape)
    if pixels.ndim < 3 or tuple(shape[-3:]) != (channels, image_size, image_size):
        if pixels.ndim >= 3 and tuple(shape[-3:]) == (image_size, image_size, channels):
            hint = (
                "channels last? move channels first with pixels.permute(..., 2, 0, 1) "
                "(torch.movedim(pixels, -1, -3)) or TorchRL's ToTensorImage transform"
            )
        elif pixels.ndim >= 3 and shape[-3] == channels:
            hint = (
                f"resize frames to {image_size}x{image_size}, or build the model with "
                f"TokenizerConfig(image_size=...) matching your frames"
            )
        else:
            hint = f"frames must be {channels}-channel images, channels first"
        raise ValueError(f"{name} must have shape {expected}; got {pixels.dtype} {shape} ({hint}).")
    if pixels.dtype == torch.uint8:
        return pixels.float().div_(255.0)
    if not pixels.is_floating_point():
        raise ValueError(
            f"{name} must be uint8 (0..255) or floating point in [0, 1]; got {pixels.dtype} {shape}. "
            f"Cast 0..255 integer frames with pixels.to(torch.uint8)."
        )
    if pixels.numel():
        lo, hi = pixels.aminmax()
        lo, hi = float(lo), float(hi)
        if not (lo >= 0.0 and hi <= 1.0):
            raise ValueError(
                f"float {name} must lie in [0, 1]; got values in [{lo:.4g}, {hi:.4g}] ({pixels.dtype} "
                f"{shape}). Divide 0..255 frames by 255, or pass them as uint8."
            )
    return pixels


def check_action(
    action: torch.Tensor, action_dim: int, batch_shape: torch.Size, name: str = "action", one_hot: bool = False
) -> torch.Tensor:
    """Validate an action ``[*, A]`` against the frames' leading dims ``[*]``; return it as float.

    Every value must be finite; with ``one_hot`` (a model built for a ``OneHot`` spec) every row
    must hold zeros and a single one.
    """
    expected = f"{list(batch_shape) + [action_dim]}"
    if not isinstance(action, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape {expected}; got {type(action).__name__}.")
    shape = list(action.shape)
    if tuple(shape) != tuple(batch_shape) + (action_dim,):
        if tuple(shape) == tuple(batch_shape) and not action.is_floating_point():
            hint = f"integer action indices? one-hot encode them with torch.nn.functional.one_hot(action, {action_dim})"
        elif tuple(shape[:-1]) == tuple(batch_shape):
            hint = (
                f"the world model was built for an action_spec of size {action_dim}; build it with "
                f"the action_spec of your env"
            )
        else:
            hint = "the action's leading dims must match the frames' leading dims"
        raise ValueError(f"{name} must have shape {expected}; got {action.dtype} {shape} ({hint}).")
    if action.dtype == torch.bool or not action.is_floating_point():
        action = action.float()
    if action.numel():
        if not bool(torch.isfinite(action).all()):
            raise ValueError(f"{name} holds NaN or inf values ({action.dtype} {shape}); actions must be finite.")
        if one_hot:
            bad_rows = ~((action == 0) | (action == 1)).all(-1) | (action.sum(-1) != 1)
            if bool(bad_rows.any()):
                bad = int(bad_rows.sum())
                raise ValueError(
                    f"{name} must be one-hot (zeros and a single one per row) for a model built with a OneHot "
                    f"action spec; {bad} of {bad_rows.numel()} rows are not (e.g. continuous, all-zero or several "
                    f"ones). One-hot encode indices with torch.nn.functional.one_hot(action, {action_dim}), or "
                    f"build the model with the continuous action spec of your env."
                )
    return action


def check_tokens(tokens: torch.Tensor, num_tokens: int, vocab_size: int, name: str = "tokens") -> torch.Tensor:
    """Validate token indices ``int64 [*, N]`` with values in ``[0, V)``."""
    if not isinstance(tokens, torch.Tensor) or tokens.is_floating_point() or tokens.dtype == torch.bool:
        got = tokens.dtype if isinstance(tokens, torch.Tensor) else type(tokens).__name__
        raise ValueError(f"{name} must be an integer tensor [*, {num_tokens}] of token indices; got {got}.")
    if tokens.ndim < 1 or tokens.shape[-1] != num_tokens:
        raise ValueError(f"{name} must have shape [*, {num_tokens}] (N tokens per frame); got {list(tokens.shape)}.")
    if tokens.numel():
        lo, hi = tokens.aminmax()
        if int(lo) < 0 or int(hi) >= vocab_size:
            raise ValueError(
                f"{name} must be token ids in [0, {vocab_size}) (the dVAE's vocabulary); got values in "
                f"[{int(lo)}, {int(hi)}]."
            )
    return tokens.long()


def fold(x: torch.Tensor, event_ndim: int) -> tuple[torch.Tensor, torch.Size]:
    """Fold all leading dims of ``x: [*, E...]`` into one: ``[B, E...]``, and return ``[*]``.

    ``[]`` leading dims become ``B = 1``; convolutions and ``bmm`` need exactly one batch dim.
    """
    lead = x.shape[: x.ndim - event_ndim]
    return x.reshape(-1, *x.shape[x.ndim - event_ndim :]), lead


def unfold(x: torch.Tensor, lead: torch.Size) -> torch.Tensor:
    """Inverse of :func:`fold`: ``[B, E...]`` back to ``[*, E...]``."""
    return x.reshape(*lead, *x.shape[1:])
