"""Contact-rich TriFinger Push data at the push_cpu preset's size (32 px, 100-step episodes): the
scripted expert (true cube pose) with a random action at each step with probability EPSILON.

    python experiments/push_small/collect_expert_mix.py ROOT [--episodes 200] [--epsilon 0.3]

Outputs: ROOT/train (seed 10) and ROOT/eval (seed 11, a fifth of the episodes) for
``recipes/fit_heads.py RUN --extra-train ROOT/train --extra-eval ROOT/eval`` and
``finetune_mix.py``; nothing under ``results/`` (the heads and plans fitted on them are in
``results/trifinger-push-small-4000/``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_compas.data import collect_dataset
from torchrl_compas.envs import make_env
from torchrl_compas.envs.trifinger_expert import EpsilonPolicy, PushExpert


def collect_expert_mix(root: Path, episodes: int = 200, epsilon: float = 0.3) -> None:
    """Write ``root/train`` (``episodes``) and ``root/eval`` (a fifth of them, at least one)."""
    spec = make_env("trifinger_push", 32).action_spec
    for split, count, seed in (("train", episodes, 10), ("eval", max(1, episodes // 5), 11)):
        policy = EpsilonPolicy(PushExpert(), epsilon, spec)
        collect_dataset("trifinger_push", root / split, episodes=count, steps=100, seed=seed, image_size=32,
                        policy=policy, overwrite=True)  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="the folder ROOT/train and ROOT/eval are written in")
    parser.add_argument("--episodes", type=int, default=200, help="train episodes (eval: a fifth)")
    parser.add_argument("--epsilon", type=float, default=0.3, help="the chance of a random action at each step")
    args = parser.parse_args(argv)
    collect_expert_mix(args.root, args.episodes, args.epsilon)


if __name__ == "__main__":
    main()
