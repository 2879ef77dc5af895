"""Push data near the cube in many pushing directions: the scripted expert's action plus Gaussian
noise of std STD (action units) at every step, clipped to the box.

    python experiments/push_shaped/collect_noisy.py STD SPLIT EPISODES SEED ROOT [--lead LEAD]
    # here: 0.3 train 400 10 and 0.3 eval 50 11 (4.0 and 0.5 min, one worker)
    # slow pushes: 0.1 train 400 20 ROOT --lead -0.03 and 0.1 eval 50 21 ROOT --lead -0.03

``--lead`` is the expert's ``lead`` (default 0.08 m ahead of the cube centre, so every push is a
fast one); -0.03 aims 3 cm behind the centre, so that the fingertip presses the cube a few
centimetres per step (slow pushes; alone it ends 5 seeded episodes at 0.015-0.101 m, the default
0.054-0.153).

Outputs: the dataset folder ``ROOT/SPLIT-EPISODESx100-seedSEED-repeat4-noisySTD[-leadLEAD]`` (the
``-lead`` tag only when ``--lead`` is given), an input of ``fit_shaped.py`` and ``fit_loop.py``;
nothing under ``results/``.
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModuleBase

from torchrl_compas.data.collect import collect_dataset, env_options
from torchrl_compas.envs.trifinger_expert import PushExpert

DEFAULT_LEAD = 0.08


class NoisyExpert(TensorDictModuleBase):
    """``PushExpert(lead=lead)``'s action ``[*, 9]`` plus Gaussian noise of std ``std``, clipped to ``[-1, 1]``."""

    def __init__(self, std: float, lead: float = DEFAULT_LEAD) -> None:
        super().__init__()
        self.expert, self.std = PushExpert(lead=lead), float(std)
        self.in_keys, self.out_keys = list(self.expert.in_keys), ["action"]
        self.name = f"expert+noise{std:g}"  # what collect_dataset's metadata records

    def forward(self, tensordict):
        action = self.expert(tensordict).get("action")
        tensordict.set("action", (action + self.std * torch.randn(action.shape)).clamp(-1, 1))
        return tensordict


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("std", type=float, help="the noise's std (action units)")
    parser.add_argument("split", type=str, help="the split's name in the folder (train, eval)")
    parser.add_argument("episodes", type=int, help="episodes of 100 steps")
    parser.add_argument("seed", type=int, help="the collection seed")
    parser.add_argument("root", type=str, help="the folder the dataset folder is written in")
    parser.add_argument("--lead", type=float, default=None,
                        help=f"the expert's lead (m; default {DEFAULT_LEAD}, then no -lead tag)")  # fmt: skip
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    lead = DEFAULT_LEAD if args.lead is None else args.lead
    tag = "" if args.lead is None else f"-lead{lead:g}"
    name = f"{args.split}-{args.episodes}x100-seed{args.seed}-repeat4-noisy{args.std:g}{tag}"
    collect_dataset("trifinger_push", f"{args.root}/{name}", episodes=args.episodes, steps=100, seed=args.seed,
                    image_size=32, workers=1, env_kwargs=env_options(4),
                    policy=NoisyExpert(args.std, lead))  # fmt: skip


if __name__ == "__main__":
    main()
