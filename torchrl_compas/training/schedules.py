"""Schedules of the paper's training: Gumbel temperature and learning-rate warmup."""

from __future__ import annotations

import math

LR_SCHEDULES = ("constant", "cosine")
"""Learning-rate schedules after the warmup (:func:`~torchrl_compas.training.helpers.make_optimizer`)."""


def cosine_tau(step: int, start: float = 1.0, end: float = 0.1, steps: int = 30_000) -> float:
    """Gumbel temperature cosine-annealed from ``start`` to ``end`` over ``steps`` steps, then ``end``.

    Examples:
        >>> cosine_tau(0), round(cosine_tau(15_000), 3), cosine_tau(30_000), cosine_tau(90_000)
        (1.0, 0.55, 0.1, 0.1)
    """
    t = min(max(step, 0) / max(steps, 1), 1.0)
    return end + (start - end) * 0.5 * (1.0 + math.cos(math.pi * t))


def linear_warmup(step: int, warmup_steps: int) -> float:
    """Learning-rate factor rising linearly to 1 over ``warmup_steps`` (1 when 0).

    Examples:
        >>> linear_warmup(0, 4), linear_warmup(3, 4), linear_warmup(10, 4), linear_warmup(0, 0)
        (0.25, 1.0, 1.0, 1.0)
    """
    if warmup_steps <= 0:
        return 1.0
    return min(1.0, (step + 1) / warmup_steps)


def linear_fade(step: int, steps: int | None) -> float:
    """Factor falling linearly from 1 at step 0 to 0 at ``steps`` (1 throughout when None): the
    codebook term's schedule, on during the first steps of a dVAE warm start only.

    Examples:
        >>> linear_fade(0, 4), linear_fade(2, 4), linear_fade(9, 4), linear_fade(9, None)
        (1.0, 0.5, 0.0, 1.0)
    """
    if steps is None:
        return 1.0
    return max(0.0, 1.0 - step / max(steps, 1))
