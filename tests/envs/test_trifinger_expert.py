from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded

from torchrl_compas.envs import make_env
from torchrl_compas.envs.trifinger import CUBE_HALF, DEFAULT_GOAL, FINGER_RADIUS
from torchrl_compas.envs.trifinger_expert import LOW, EpsilonPolicy, PushExpert, dense_push_reward
from torchrl_compas.planning import control


def _targets(action: torch.Tensor) -> torch.Tensor:
    """Absolute fingertip targets [3, 3] of a PushExpert action (its inverse map)."""
    expert = PushExpert()
    return ((action.double().view(3, 3) + 1) / 2 * (expert.hi - expert.lo) + expert.lo).float()


def test_the_expert_pushes_along_the_line_to_the_goal_once_behind_the_cube():
    goal = torch.tensor(DEFAULT_GOAL)
    cube = torch.tensor([-0.04, -0.03])
    d = (goal - cube) / (goal - cube).norm()
    behind = cube - d * (CUBE_HALF + 0.03)
    fingers = torch.tensor([[*behind.tolist(), 0.022], [0.0, 0.1, 0.1], [0.0, -0.1, 0.1]])
    td = TensorDict({"object_poses": torch.tensor([[*cube.tolist(), CUBE_HALF, 1, 0, 0, 0]]),
                     "fingertip_positions": fingers}, batch_size=[])  # fmt: skip
    t = _targets(PushExpert()(td)["action"])
    ahead = t[0, :2] - cube
    assert torch.allclose(ahead / ahead.norm(), d, atol=1e-4)  # towards the goal, through the cube
    assert t[0, 2] == torch.tensor(LOW, dtype=torch.float32) and (t[1:, 2] > 0.1).all()  # the others parked
    # a fingertip in front of the cube first travels high to the point behind it
    td["fingertip_positions"][0, :2] = cube + d * 0.06
    t = _targets(PushExpert()(td)["action"])
    assert t[0, 2] > 0.1 and torch.allclose(t[0, :2], cube - d * (CUBE_HALF * 1.42 + 0.025), atol=1e-4)


def test_the_expert_brings_the_cube_closer_to_the_goal_than_random_actions():
    def make():
        return make_env("trifinger_push", 32, max_episode_steps=30)

    expert = control(make, PushExpert(), episodes=4, steps=30, seed=3)
    random = control(make, None, episodes=4, steps=30, seed=3)
    assert -expert["final_reward"][0] < -random["final_reward"][0] - 0.03


def test_epsilon_policy_keeps_the_experts_action_at_zero_and_draws_from_the_spec_otherwise():
    spec = Bounded(-1.0, 1.0, shape=(9,))
    td = TensorDict({"object_poses": torch.tensor([[[0.0, 0.0, CUBE_HALF, 1, 0, 0, 0]]]).expand(400, 1, 7),
                     "fingertip_positions": torch.full((400, 3, 3), 0.1)}, batch_size=[400])  # fmt: skip
    expert = PushExpert()(td.clone())["action"]
    assert torch.equal(EpsilonPolicy(PushExpert(), 0.0, spec)(td.clone())["action"], expert)
    torch.manual_seed(0)
    mixed = EpsilonPolicy(PushExpert(), 0.25, spec)(td.clone())["action"]
    replaced = (mixed != expert).any(-1)
    assert 0.18 < replaced.float().mean() < 0.32  # about a quarter of the rows, each a whole action
    assert spec.is_in(mixed) and torch.equal(mixed[~replaced], expert[~replaced])
    with pytest.raises(ValueError, match="epsilon must lie in"):
        EpsilonPolicy(PushExpert(), 1.5, spec)


def test_control_shows_the_policy_the_seeded_initial_state_at_its_first_step():
    """The collector makes its first observation with an unseeded reset before it is seeded; the
    first action of a policy that reads observations came from that stale state (a different
    one at every run: the expert's first-episode return varied from -2.2 to -3.7)."""

    def make():
        return make_env("trifinger_push", 32, max_episode_steps=2)

    class FirstSeen(TensorDictModuleBase):
        in_keys, out_keys = ["object_poses"], ["action"]

        def __init__(self):
            super().__init__()
            self.seen: list[torch.Tensor] = []

        def forward(self, td):
            self.seen.append(td["object_poses"].clone())
            return td.set("action", torch.zeros(*td.batch_size, 9))

    runs = []
    for _ in range(2):
        policy = FirstSeen()
        control(make, policy, episodes=1, steps=2, seed=5)
        runs.append(policy.seen[-2])  # the first of the 2 steps (the collector probes the policy before)
    seeded = make().reset(seed=5)["object_poses"]
    assert torch.equal(runs[0], seeded) and torch.equal(runs[1], seeded)


def test_dense_push_reward_rewards_the_fingertip_behind_the_cube_on_the_line_from_the_goal():
    goal = torch.tensor(DEFAULT_GOAL)
    cube = torch.tensor([goal[0] - 0.1, goal[1], CUBE_HALF])  # 10 cm from the goal, along -x
    behind = torch.tensor([cube[0] - (CUBE_HALF * 1.42 + FINGER_RADIUS + 0.005), cube[1], LOW])
    ahead = torch.tensor([cube[0] + 0.07, cube[1], LOW])  # as far from the centre, on the goal side
    parked = torch.tensor([[0.0, 0.1, 0.15], [0.0, -0.1, 0.15]])
    at = lambda tip: torch.cat([tip[None], parked])  # noqa: E731
    # the cube-to-goal distance alone when a fingertip is exactly behind the cube
    assert float(dense_push_reward(cube, at(behind), behind=True)) == pytest.approx(-0.1, abs=1e-6)
    # the centre term cannot tell the two sides apart; the behind term can
    centre_ahead, centre_behind = float(dense_push_reward(cube, at(ahead))), float(dense_push_reward(cube, at(behind)))
    assert centre_ahead == pytest.approx(centre_behind, abs=3e-3)
    gap = float(dense_push_reward(cube, at(behind), behind=True) - dense_push_reward(cube, at(ahead), behind=True))
    assert gap == pytest.approx(0.33 * float((ahead - behind).norm()), abs=1e-6)
    # the nearest fingertip counts, and batch dimensions pass through
    both = torch.stack([at(behind), at(ahead)])
    assert dense_push_reward(cube.expand(2, 3), both, behind=True).shape == (2,)
