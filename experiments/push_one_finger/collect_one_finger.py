"""Push data in the one-finger planner's action space: at each step the scripted expert's action
or, with probability EPS, a uniform draw of fingertip 0's target with the other two parked
(``plan.py push --one-finger``'s subspace): contacts from every side, in the space the planner searches.

    python experiments/push_one_finger/collect_one_finger.py EPS SPLIT EPISODES SEED ROOT
    # here: 0.5 train 400 30 and 0.5 eval 50 31 (2 workers)

Outputs: the dataset folder ``ROOT/SPLIT-EPISODESx100-seedSEED-repeat4-one-fingerEPS``, an input of
``push_shaped/fit_shaped.py`` and ``push_loop/fit_loop.py``; nothing under ``results/``.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModuleBase

from torchrl_compas.data.collect import collect_dataset, env_options
from torchrl_compas.envs.trifinger_expert import PushExpert, one_fingertip_subspace


class OneFingerMix(TensorDictModuleBase):
    """``PushExpert``'s action, replaced with probability ``eps`` by a uniform one-finger action."""

    def __init__(self, eps: float) -> None:
        super().__init__()
        self.expert, self.eps, self.subspace = PushExpert(), float(eps), one_fingertip_subspace()
        self.in_keys, self.out_keys = list(self.expert.in_keys), ["action"]
        self.name = f"expert+one-finger-random{eps:g}"  # what collect_dataset's metadata records

    def forward(self, tensordict):
        action = self.expert(tensordict).get("action")
        random = self.subspace.full_action(torch.rand(*action.shape[:-1], 3) * 2 - 1)
        pick = torch.rand(action.shape[:-1] + (1,)) < self.eps
        tensordict.set("action", torch.where(pick, random, action))
        return tensordict


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("eps", type=float, help="the chance of a uniform one-finger action at each step")
    parser.add_argument("split", type=str, help="the split's name in the folder (train, eval)")
    parser.add_argument("episodes", type=int, help="episodes of 100 steps")
    parser.add_argument("seed", type=int, help="the collection seed")
    parser.add_argument("root", type=str, help="the folder the dataset folder is written in")
    parser.add_argument("--workers", type=int, default=2, help="collector processes")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    name = f"{args.split}-{args.episodes}x100-seed{args.seed}-repeat4-one-finger{args.eps:g}"
    collect_dataset("trifinger_push", f"{args.root}/{name}", episodes=args.episodes, steps=100, seed=args.seed,
                    image_size=32, workers=args.workers, env_kwargs=env_options(4),
                    policy=OneFingerMix(args.eps))  # fmt: skip


if __name__ == "__main__":
    main()
