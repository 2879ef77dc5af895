"""Closed-loop control of a real env through a TorchRL ``Collector``, with episode statistics."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from tqdm.auto import tqdm


class TimedPolicy(TensorDictModuleBase):
    """Wraps a policy and accumulates its wall time and number of calls."""

    def __init__(self, policy: TensorDictModuleBase) -> None:
        super().__init__()
        self.policy = policy
        self.in_keys, self.out_keys = policy.in_keys, policy.out_keys
        self.seconds, self.calls = 0.0, 0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        t0 = time.perf_counter()
        out = self.policy(tensordict)
        self.seconds += time.perf_counter() - t0
        self.calls += 1 if tensordict.batch_size == torch.Size([]) else tensordict.batch_size.numel()
        return out


def control(
    make_env: Callable[[], EnvBase],
    policy: TensorDictModuleBase | None,
    *,
    episodes: int,
    steps: int,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Run ``episodes`` seeded episodes of ``steps`` steps with ``policy`` (None: random actions)
    through a ``Collector``; the env must end its episodes after ``steps`` steps. ``progress``
    shows a bar over the episodes.

    Returns ``{"returns": [...], "final_rewards": [...], "return": (mean, std),
    "final_reward": (mean, std), "actions_per_s": policy calls per second of policy time}``.
    """
    timed = TimedPolicy(policy) if policy is not None else None
    torch.manual_seed(seed)  # the random policy
    collector = Collector(
        make_env,
        policy=timed,
        frames_per_batch=steps,
        total_frames=episodes * steps,
        auto_register_policy_transforms=False,
    )
    collector.set_seed(seed)
    # the collector made its first observation with an unseeded reset, before set_seed: reset it
    # again with the seed, else a policy that reads observations (a planner, the expert) acts on
    # another initial state at its first step (of a different one at every run)
    collector.reset(seed=seed)
    returns, finals = [], []
    bar = None
    if progress:
        bar = tqdm(total=episodes, desc="control episodes", unit="ep", dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        for batch in collector:
            reward = batch.get(("next", "reward")).reshape(-1)
            returns.append(float(reward.sum()))
            finals.append(float(reward[-1]))
            if bar is not None:
                bar.update(1)
    finally:
        collector.shutdown()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0

    def stats(values):
        return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0

    out: dict[str, Any] = {"returns": returns, "final_rewards": finals, "return": stats(returns),
                           "final_reward": stats(finals), "wall_s": wall}  # fmt: skip
    if timed is not None and timed.calls:
        out["actions_per_s"] = timed.calls / timed.seconds
    return out
