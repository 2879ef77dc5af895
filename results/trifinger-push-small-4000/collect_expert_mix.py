"""Contact-rich TriFinger Push data at the push_cpu preset's size (32 px, 100-step episodes): the
scripted expert (true cube pose) with a random action at each step with probability EPSILON.

    python results/trifinger-push-small-4000/collect_expert_mix.py ROOT [EPISODES] [EPSILON]

writes ROOT/train (seed 10) and ROOT/eval (seed 11, a fifth of the episodes) for
``recipes/fit_heads.py RUN --extra-train ROOT/train --extra-eval ROOT/eval``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from torchrl_compas.data import collect_dataset
from torchrl_compas.envs import make_env
from torchrl_compas.planning.scripted import EpsilonPolicy, PushExpert

root = Path(sys.argv[1])
episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 200
epsilon = float(sys.argv[3]) if len(sys.argv) > 3 else 0.3
spec = make_env("trifinger_push", 32).action_spec
for split, count, seed in (("train", episodes, 10), ("eval", max(1, episodes // 5), 11)):
    policy = EpsilonPolicy(PushExpert(), epsilon, spec)
    collect_dataset("trifinger_push", root / split, episodes=count, steps=100, seed=seed, image_size=32,
                    policy=policy, overwrite=True)  # fmt: skip
