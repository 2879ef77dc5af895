"""Push data in the one-finger planner's action space: at each step the scripted expert's action
or, with probability EPS, a uniform draw of fingertip 0's target with the other two parked
(``plan.py --one-finger``'s subspace): contacts from every side, in the space the planner searches.

    python results/trifinger-push-dynamics/one-finger/collect_one_finger.py EPS SPLIT EPISODES SEED ROOT
    # here: 0.5 train 400 30 and 0.5 eval 50 31 (2 workers)
"""

from __future__ import annotations

import sys

import torch
from tensordict.nn import TensorDictModuleBase

from torchrl_compas.data.collect import collect_dataset, repeat_kwargs
from torchrl_compas.planning.scripted import PushExpert, one_fingertip_subspace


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


if __name__ == "__main__":
    torch.set_num_threads(1)
    eps, split, episodes, seed, root = float(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    collect_dataset("trifinger_push", f"{root}/{split}-{episodes}x100-seed{seed}-repeat4-one-finger{eps:g}",
                    episodes=episodes, steps=100, seed=seed, image_size=32, workers=2, env_kwargs=repeat_kwargs(4),
                    policy=OneFingerMix(eps))  # fmt: skip
