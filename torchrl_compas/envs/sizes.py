"""Which frame sizes each env renders: one rule, used by the envs and by the recipes' config check."""

from __future__ import annotations

SIZE_RULES = {
    "pong": (4, None, "a positive multiple of 4 (the dVAE downsamples by 4)"),
    "trifinger_push": (16, 256, "a multiple of 4 in [16, 256]"),
    "trifinger_stack": (16, 256, "a multiple of 4 in [16, 256]"),
    "shapes": (20, None, "a multiple of 4 and at least 20 (5 cells of 4+ pixels)"),
}
"""``env: (smallest, largest or None, rule in words)``; every size is a multiple of 4."""


def check_image_size(env: str, image_size: object) -> None:
    """Raise ``ValueError`` unless ``image_size`` is a frame side ``env`` renders.

    Examples:
        >>> check_image_size("shapes", 20)
        >>> check_image_size("shapes", 30)
        Traceback (most recent call last):
        ...
        ValueError: image_size must be a multiple of 4 and at least 20 (5 cells of 4+ pixels); got 30.
    """
    low, high, words = SIZE_RULES[env]
    ok = isinstance(image_size, int) and not isinstance(image_size, bool) and image_size % 4 == 0
    if not ok or image_size < low or (high is not None and image_size > high):
        raise ValueError(f"image_size must be {words}; got {image_size!r}.")
