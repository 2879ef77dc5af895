"""Where a dataset split lives: the one naming rule that collection, training and evaluation share.

A split is named by everything that makes its content: the env, the frame size, the split
(train or eval), its episode count and length, the seed it was collected with, and, when they
are not the defaults, the env's action repeat, the collection policy and TriFinger's drawn arms
(:func:`variant`)::

    ROOT/ENV-SIZEpx/SPLIT-EPISODESxSTEPS-seedSEED[-VARIANT]
    e.g. data/shapes-20px/train-1000x100-seed0, data/trifinger_push-32px/train-1000x100-seed0-repeat4-expert0.5

so two configs share a folder only when they would collect the same data.
"""

from __future__ import annotations

from pathlib import Path

SPLITS: dict[str, dict[str, dict[str, int]]] = {
    "pong": {"train": {"episodes": 1200, "steps": 100}, "eval": {"episodes": 1000, "steps": 100}},
    "trifinger_push": {"train": {"episodes": 1200, "steps": 100}, "eval": {"episodes": 1000, "steps": 100}},
    "trifinger_stack": {"train": {"episodes": 1200, "steps": 100}, "eval": {"episodes": 1000, "steps": 100}},
    "shapes": {"train": {"episodes": 1000, "steps": 100}, "eval": {"episodes": 1000, "steps": 100}},
}
"""The paper's split sizes (Shapes: C-SWM's). Seeds: :func:`split_seed`."""

SPLIT_NAMES = ("train", "eval")


def split_seed(split: str, data_seed: int = 0) -> int:
    """The collection seed of a split: ``2 * data_seed`` for train, ``2 * data_seed + 1`` for eval
    (data seed 0: the paper's train seed 0 and eval seed 1), so train and eval never share one.

    Examples:
        >>> split_seed("train"), split_seed("eval"), split_seed("eval", data_seed=3)
        (0, 1, 7)
    """
    if split not in SPLIT_NAMES:
        raise ValueError(f"split must be one of {SPLIT_NAMES}; got {split!r}.")
    if not isinstance(data_seed, int) or isinstance(data_seed, bool) or data_seed < 0:
        raise ValueError(f"data_seed must be an int >= 0; got {data_seed!r}.")
    return 2 * data_seed + (split == "eval")


def variant(action_repeat: int = 1, policy: str = "random", arms: bool = False) -> str:
    """The folder-name tag of a split collected with a non-default action repeat, policy or
    drawn arms (``""`` for the paper's: one action per control period, random actions).

    Examples:
        >>> variant(), variant(4), variant(4, "expert:0.5"), variant(arms=True)
        ('', 'repeat4', 'repeat4-expert0.5', 'arms')
    """
    tags = [f"repeat{int(action_repeat)}"] if int(action_repeat) != 1 else []
    tags += [] if policy == "random" else [policy.replace(":", "")]
    tags += ["arms"] if arms else []
    return "-".join(tags)


def split_path(
    root: str | Path,
    env: str,
    split: str,
    *,
    image_size: int,
    episodes: int,
    steps: int,
    seed: int,
    action_repeat: int = 1,
    policy: str = "random",
    arms: bool = False,
) -> Path:
    """The folder of a split (see the module docstring).

    Examples:
        >>> split_path("data", "shapes", "train", image_size=20, episodes=1000, steps=100, seed=0).as_posix()
        'data/shapes-20px/train-1000x100-seed0'
    """
    if split not in SPLIT_NAMES:
        raise ValueError(f"split must be one of {SPLIT_NAMES}; got {split!r}.")
    tag = variant(action_repeat, policy, arms)
    name = f"{split}-{int(episodes)}x{int(steps)}-seed{int(seed)}" + (f"-{tag}" if tag else "")
    return Path(root) / f"{env}-{int(image_size)}px" / name


def collect_command(
    root: str | Path,
    env: str,
    split: str,
    *,
    image_size: int,
    episodes: int,
    steps: int,
    data_seed: int,
    action_repeat: int = 1,
    policy: str = "random",
    workers: int | None = None,
    arms: bool = False,
) -> str:
    """The ``recipes/collect.py`` command that writes exactly :func:`split_path`'s folder (with
    ``workers``: those collector processes, whose count the episodes depend on)."""
    extra = f" --action-repeat {action_repeat}" if int(action_repeat) != 1 else ""
    extra += f" --policy {policy}" if policy != "random" else ""
    extra += " --arms" if arms else ""
    extra += f" --workers {workers}" if workers is not None else ""
    return (
        f"python recipes/collect.py --env {env} --split {split} --root {root} --image-size {image_size} "
        f"--episodes {episodes} --steps {steps} --data-seed {data_seed}{extra}"
    )
