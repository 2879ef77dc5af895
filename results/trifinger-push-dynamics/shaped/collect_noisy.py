"""Push data near the cube in many pushing directions: the scripted expert's action plus Gaussian
noise of std STD (action units) at every step, clipped to the box.

    python results/trifinger-push-dynamics/shaped/collect_noisy.py STD SPLIT EPISODES SEED ROOT
    # here: 0.3 train 400 10 and 0.3 eval 50 11 (4.0 and 0.5 min, one worker)
"""

from __future__ import annotations

import sys

import torch
from tensordict.nn import TensorDictModuleBase

from torchrl_compas.data.collect import collect_dataset, repeat_kwargs
from torchrl_compas.planning.scripted import PushExpert


class NoisyExpert(TensorDictModuleBase):
    def __init__(self, std: float) -> None:
        super().__init__()
        self.expert, self.std = PushExpert(), float(std)
        self.in_keys, self.out_keys = list(self.expert.in_keys), ["action"]
        self.name = f"expert+noise{std:g}"  # what collect_dataset's metadata records

    def forward(self, tensordict):
        action = self.expert(tensordict).get("action")
        tensordict.set("action", (action + self.std * torch.randn(action.shape)).clamp(-1, 1))
        return tensordict


if __name__ == "__main__":
    torch.set_num_threads(1)
    std, split, episodes, seed, root = float(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    collect_dataset("trifinger_push", f"{root}/{split}-{episodes}x100-seed{seed}-repeat4-noisy{std:g}",
                    episodes=episodes, steps=100, seed=seed, image_size=32, workers=1, env_kwargs=repeat_kwargs(4),
                    policy=NoisyExpert(std))  # fmt: skip
