from __future__ import annotations

import warnings

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import InitTracker, TransformedEnv

from torchrl_compas.envs import make_env
from torchrl_compas.envs.init_flag import IS_INIT

pytest.importorskip("ale_py")
pytest.importorskip("mujoco")

SMALL = {"pong": 32, "trifinger_push": 24, "shapes": 20}


@pytest.mark.parametrize("name", sorted(SMALL))
def test_is_init_marks_exactly_the_reset_observations_as_an_init_tracker_does(name):
    """A rollout across two episodes: ``is_init`` is True at both resets and nowhere else, the same
    flags an ``InitTracker`` writes (which does nothing here, the key being there already)."""
    kwargs = {"max_episode_steps": 3} if name != "shapes" else {"max_steps": 3}
    env = make_env(name, SMALL[name], seed=0, **kwargs)
    assert env.observation_spec[IS_INIT].dtype == torch.bool and env.observation_spec[IS_INIT].shape == (1,)
    rollout = env.rollout(6, break_when_any_done=False)
    flags = rollout.get(IS_INIT).reshape(-1).tolist()
    assert flags == [True, False, False, True, False, False]
    assert not rollout.get(("next", IS_INIT)).any()
    tracked = TransformedEnv(make_env(name, SMALL[name], seed=0, **kwargs), InitTracker())
    assert tracked.rollout(6, break_when_any_done=False).get(IS_INIT).reshape(-1).tolist() == flags


def test_a_collector_with_a_module_policy_warns_about_no_missing_transform():
    """TorchRL 0.14 warns (``FutureWarning``) for any module policy in an env without ``is_init``."""
    env = make_env("shapes", 20, seed=0, num_objects=2, max_steps=4)
    policy = TensorDictModule(_OneHotOfPositions(), in_keys=["positions"], out_keys=["action"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        collector = Collector(env, policy, frames_per_batch=4, total_frames=8)
        batches = list(collector)
        collector.shutdown()
    assert len(batches) == 2 and batches[0].get(IS_INIT).reshape(-1).tolist() == [True, False, False, False]


class _OneHotOfPositions(torch.nn.Module):
    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.one_hot(positions[..., 0, 0] % 8, 8).bool()
