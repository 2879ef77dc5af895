"""Push data near the cube in many pushing directions: the scripted expert's action plus Gaussian
noise of std STD (action units) at every step, clipped to the box.

    python results/trifinger-push-dynamics/shaped/collect_noisy.py STD SPLIT EPISODES SEED ROOT [LEAD]
    # here: 0.3 train 400 10 and 0.3 eval 50 11 (4.0 and 0.5 min, one worker)
    # slow pushes: 0.1 train 400 20 ROOT -0.03 and 0.1 eval 50 21 ROOT -0.03

``LEAD`` is the expert's ``lead`` (default 0.08 m ahead of the cube centre, so every push is a fast
one); -0.03 aims 3 cm behind the centre, so that the fingertip presses the cube a few centimetres
per step (slow pushes; alone it ends 5 seeded episodes at 0.015-0.101 m, the default 0.054-0.153).
"""

from __future__ import annotations

import sys

import torch
from tensordict.nn import TensorDictModuleBase

from torchrl_compas.data.collect import collect_dataset, repeat_kwargs
from torchrl_compas.planning.scripted import PushExpert


class NoisyExpert(TensorDictModuleBase):
    def __init__(self, std: float, lead: float = 0.08) -> None:
        super().__init__()
        self.expert, self.std = PushExpert(lead=lead), float(std)
        self.in_keys, self.out_keys = list(self.expert.in_keys), ["action"]
        self.name = f"expert+noise{std:g}"  # what collect_dataset's metadata records

    def forward(self, tensordict):
        action = self.expert(tensordict).get("action")
        tensordict.set("action", (action + self.std * torch.randn(action.shape)).clamp(-1, 1))
        return tensordict


if __name__ == "__main__":
    torch.set_num_threads(1)
    std, split, episodes, seed, root = float(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    lead = float(sys.argv[6]) if len(sys.argv) > 6 else 0.08
    tag = f"-lead{lead:g}" if len(sys.argv) > 6 else ""
    collect_dataset("trifinger_push", f"{root}/{split}-{episodes}x100-seed{seed}-repeat4-noisy{std:g}{tag}",
                    episodes=episodes, steps=100, seed=seed, image_size=32, workers=1, env_kwargs=repeat_kwargs(4),
                    policy=NoisyExpert(std, lead))  # fmt: skip
