"""The command line of dataset collection (``recipes/collect.py``, ``python -m
torchrl_compas.data.cli``): collect a split, or check one against its sizes and checksums."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from torchrl_compas.data.collect import collect_dataset, collection_setup
from torchrl_compas.data.dataset import load_dataset
from torchrl_compas.data.splits import SPLITS, split_path, split_seed
from torchrl_compas.envs import DEFAULT_IMAGE_SIZE, ENV_NAMES

logger = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> None:
    """``python recipes/collect.py --env pong --split train --root data``: the split goes to
    :func:`~torchrl_compas.data.splits.split_path`, the folder ``recipes/train.py`` reads."""
    parser = argparse.ArgumentParser(description="Collect the paper's random-policy datasets.")
    parser.add_argument("--env", choices=ENV_NAMES, required=True)
    parser.add_argument("--split", choices=("train", "eval", "both"), default="both")
    where = "datasets go to ROOT/ENV-SIZEpx/SPLIT-EPISODESxSTEPS-seedSEED (train.py's env.data_root)"
    parser.add_argument("--root", type=Path, default=Path("data"), help=where)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=None, help="override the split's episode count")
    parser.add_argument("--steps", type=int, default=None, help="override the split's episode length")
    parser.add_argument("--image-size", type=int, default=None)
    parser.add_argument(
        "--data-seed", type=int, default=0, help="train seed 2*S, eval seed 2*S+1 (train.py's env.data_seed)"
    )
    parser.add_argument("--action-repeat", type=int, default=1,
                        help="TriFinger: 0.04 s control periods per action (train.py's env.action_repeat)")  # fmt: skip
    parser.add_argument("--policy", default="random",
                        help="random, or expert:EPS on TriFinger Push (train.py's env.policy)")  # fmt: skip
    parser.add_argument("--arms", action="store_true",
                        help="TriFinger: draw each fingertip's arm (train.py's env.arms)")  # fmt: skip
    parser.add_argument("--overwrite", action="store_true", help="replace a folder that already holds data")
    parser.add_argument("--verify", action="store_true",
                        help="collect nothing: check the split(s) against their sizes and checksums")  # fmt: skip
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    size = args.image_size or DEFAULT_IMAGE_SIZE[args.env]
    if args.action_repeat != 1 and not args.env.startswith("trifinger"):
        parser.error(f"--action-repeat is TriFinger's; {args.env} sets its frame skip itself.")
    if args.arms and not args.env.startswith("trifinger"):
        parser.error(f"--arms is TriFinger's (each fingertip's drawn arm); {args.env} has none.")
    options = {"action_repeat": args.action_repeat, "policy": args.policy, "arms": args.arms}
    try:
        setup = collection_setup(args.env, size, workers=args.workers, **options)
    except ValueError as err:
        parser.error(str(err))
    for split in ("train", "eval") if args.split == "both" else (args.split,):
        spec = SPLITS[args.env][split]
        episodes, steps = args.episodes or spec["episodes"], args.steps or spec["steps"]
        seed = split_seed(split, args.data_seed)
        path = split_path(
            args.root, args.env, split, image_size=size, episodes=episodes, steps=steps, seed=seed, **options
        )
        if args.verify:
            load_dataset(path, env=args.env, verify=True)
            logger.info("%s: sizes and checksums match", path)
            continue
        collect_dataset(
            args.env, path, episodes=episodes, steps=steps, seed=seed, image_size=size,
            overwrite=args.overwrite, **setup,
        )  # fmt: skip


if __name__ == "__main__":
    main()
