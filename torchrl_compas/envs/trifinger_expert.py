"""A scripted TriFinger Push expert that reads the true cube pose: the upper reference of control.

It is not a learned policy and sees what no world model sees (``object_poses``,
``fingertip_positions``): fingertip 0 rises, moves above the point behind the cube on the line
from the goal, descends, and pushes the cube along that line; the other two stay high. Stateless:
each step's phase is read from the geometry.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas.envs.action_subspace import ActionSubspace
from torchrl_compas.envs.trifinger import CUBE_HALF, DEFAULT_GOAL, FINGER_RADIUS, FINGER_XY, FINGER_Z

LOW, HIGH, PARKED = FINGER_RADIUS + 0.002, 0.11, 0.15
"""Fingertip heights (m): pushing, travelling above the cube, and out of the way."""


def behind_point(cube_xy: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """Where a fingertip pushes the cube from: ``cube_xy [*, 2]`` minus the unit ``direction
    [*, 2]`` to the goal times the cube's half-diagonal plus the fingertip's radius and 5 mm,
    clipped to the fingertips' box (m)."""
    return (cube_xy - direction * (CUBE_HALF * 1.42 + FINGER_RADIUS + 0.005)).clamp(-FINGER_XY, FINGER_XY)


class PushExpert(TensorDictModuleBase):
    """Scripted Push policy: ``object_poses [*, 1, 7]``, ``fingertip_positions [*, 3, 3]`` ->
    ``action [*, 9]`` (absolute fingertip targets in ``[-1, 1]``, TriFinger's default action mode).

    Args:
        goal: the cube's goal ``(x, y)`` in metres (the env's).
        lead: how far ahead of the cube the pushing fingertip aims (m).
        action_key: where the action is written.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"object_poses": torch.tensor([[0.0, 0.0, 0.03, 1.0, 0.0, 0.0, 0.0]]),
        ...                  "fingertip_positions": torch.tensor([[0.12, 0.0, 0.1], [-0.06, 0.1, 0.1],
        ...                                                       [-0.06, -0.1, 0.1]])}, batch_size=[])
        >>> PushExpert()(td)["action"].shape
        torch.Size([9])
    """

    def __init__(self, goal: tuple[float, float] = DEFAULT_GOAL, lead: float = 0.08, action_key: NestedKey = "action"):
        super().__init__()
        self.goal = torch.tensor(goal, dtype=torch.float64)
        self.lead = float(lead)
        self.in_keys = ["object_poses", "fingertip_positions"]
        self.out_keys = [action_key]
        lo = torch.tensor([-FINGER_XY, -FINGER_XY, FINGER_Z[0]], dtype=torch.float64)
        hi = torch.tensor([FINGER_XY, FINGER_XY, FINGER_Z[1]], dtype=torch.float64)
        self.lo, self.hi = lo, hi

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        cube = tensordict.get("object_poses")[..., 0, :2].double()  # [*, 2]
        fingers = tensordict.get("fingertip_positions").double()  # [*, 3, 3]
        v = self.goal - cube
        dist = v.norm(dim=-1, keepdim=True)
        d = v / (dist + 1e-9)
        behind = behind_point(cube, d)
        f = fingers[..., 0, :]
        rel = f[..., :2] - cube
        along = (rel * d).sum(-1, keepdim=True)
        side = (rel - along * d).norm(dim=-1, keepdim=True)
        aligned = (along < -CUBE_HALF) & (side < 0.02)
        low = f[..., 2:3] < 0.035
        push = torch.cat([cube + d * dist.clamp(max=self.lead), torch.full_like(dist, LOW)], -1)
        descend = torch.cat([behind, torch.full_like(dist, LOW)], -1)
        travel = torch.cat([behind, torch.full_like(dist, HIGH)], -1)
        above = (f[..., :2] - behind).norm(dim=-1, keepdim=True) < 0.01
        target0 = torch.where(aligned & low, push, torch.where(aligned | above, descend, travel))
        targets = fingers.clone()
        targets[..., 0, :] = target0
        targets[..., 1:, 2] = PARKED
        tensordict.set(self.out_keys[0], self.action_of(targets))
        return tensordict

    def action_of(self, targets: torch.Tensor) -> torch.Tensor:
        """Fingertip targets ``[*, 3, 3]`` (m) -> the absolute action ``[*, 9]`` in ``[-1, 1]``."""
        return (2 * (targets - self.lo) / (self.hi - self.lo) - 1).clamp(-1, 1).flatten(-2).to(torch.float32)


class ParkedFingers(PushExpert):
    """Reference policy: every fingertip rises and stays above its spot, so the cube stays where
    it started (the final distance of this policy is the initial one). A planner that beats
    random actions only by not knocking the cube away does no better than this."""

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        targets = tensordict.get("fingertip_positions").double().clone()
        targets[..., 2] = PARKED
        tensordict.set(self.out_keys[0], self.action_of(targets))
        return tensordict


class EpsilonPolicy(TensorDictModuleBase):
    """``policy``'s action, replaced at each step with probability ``epsilon`` by a uniform draw
    from ``action_spec``: data that holds a scripted expert's contacts and random actions around
    them (``collect_dataset(..., policy=EpsilonPolicy(PushExpert(), 0.5, env.action_spec))``).

    Draws use torch's global generator, which ``collect_dataset`` seeds.

    Args:
        policy: a module writing ``action_key``.
        epsilon: probability in ``[0, 1]`` of a random action.
        action_spec: the env's action spec (``rand()`` gives the random action).
        action_key: where both write the action.
    """

    def __init__(self, policy: TensorDictModuleBase, epsilon: float, action_spec, action_key: NestedKey = "action"):
        super().__init__()
        if not 0.0 <= float(epsilon) <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1]; got {epsilon!r}.")
        self.policy, self.epsilon, self.action_spec = policy, float(epsilon), action_spec
        self.in_keys, self.out_keys = list(policy.in_keys), [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.policy(tensordict)
        action = tensordict.get(self.out_keys[0])
        batch = action.shape[: action.ndim - len(self.action_spec.shape)]
        random = self.action_spec.rand(batch).to(action.dtype)
        pick = torch.rand(batch, device=action.device) < self.epsilon
        pick = pick.reshape(*batch, *([1] * len(self.action_spec.shape)))
        tensordict.set(self.out_keys[0], torch.where(pick, random, action))
        return tensordict


POLICIES = ("random", "expert:EPS")
"""Collection policies by name: uniform random actions (the paper's datasets), or, on TriFinger
Push only, :class:`PushExpert` with a random action at each step with probability ``EPS``."""


def parse_policy(policy: str, env: str) -> float | None:
    """The epsilon of a collection-policy name (``None`` for ``"random"``), checked against ``env``.

    Examples:
        >>> parse_policy("random", "shapes"), parse_policy("expert:0.5", "trifinger_push")
        (None, 0.5)
    """
    if policy == "random":
        return None
    head, _, eps = str(policy).partition(":")
    try:
        epsilon = float(eps)
    except ValueError:
        epsilon = -1.0
    if head != "expert" or not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"Unknown collection policy {policy!r}; expected one of {POLICIES} with EPS in [0, 1].")
    if env != "trifinger_push":
        raise ValueError(f"Collection policy {policy!r} is the TriFinger Push expert; env {env!r} collects 'random'.")
    return epsilon


def collection_policy(policy: str, env: str, action_spec) -> TensorDictModuleBase | None:
    """The policy :func:`~torchrl_compas.data.collect_dataset` collects with, from its name
    (:func:`parse_policy`): ``None`` (random actions) or ``EpsilonPolicy(PushExpert(), EPS, action_spec)``."""
    epsilon = parse_policy(policy, env)
    if epsilon is None:
        return None
    module = EpsilonPolicy(PushExpert(), epsilon, action_spec)
    module.name = policy  # what collect_dataset's metadata records
    return module


def one_fingertip_subspace(finger: int = 0, height: float | None = None) -> ActionSubspace:
    """Push's action with only fingertip ``finger``'s ``(x, y, z)`` target free (3 dimensions
    instead of 9): the other two are held above their spots at reset (radius 0.12 m, angles
    ``2 pi i / 3``) at the parked height, as :class:`PushExpert` uses them. With ``height`` (m),
    its target height is held there too (2 dimensions; ``LOW``: pushing height). Wrap the
    imagined and the real env with it (:class:`~torchrl_compas.envs.action_subspace.ActionSubspace`).

    Examples:
        >>> one_fingertip_subspace().full_action(torch.zeros(3)).shape
        torch.Size([9])
    """
    if finger not in (0, 1, 2):
        raise ValueError(f"finger must be 0, 1 or 2; got {finger!r}.")
    angles = torch.arange(3, dtype=torch.float64) * (2 * torch.pi / 3)
    parked = torch.stack([0.12 * angles.cos(), 0.12 * angles.sin(), torch.full((3,), PARKED, dtype=torch.float64)], -1)
    if height is not None:
        if not FINGER_Z[0] <= height <= FINGER_Z[1]:
            raise ValueError(f"height must lie in [{FINGER_Z[0]}, {FINGER_Z[1]}] m; got {height!r}.")
        parked[finger, 2] = height
    fixed = PushExpert().action_of(parked)  # [9]
    return ActionSubspace(range(3 * finger, 3 * finger + (3 if height is None else 2)), fixed)


def dense_push_reward(
    cube: torch.Tensor,
    fingers: torch.Tensor,
    weight: float = 0.33,
    behind: bool = False,
    goal: tuple[float, float] = DEFAULT_GOAL,
) -> torch.Tensor:
    """A dense Push planning reward, CausalWorld's kind: minus the cube-to-goal distance minus
    ``weight`` times the nearest fingertip's distance to the cube centre or, with ``behind``, to
    the point behind the cube on the line from the goal at pushing height (where
    :class:`PushExpert` descends; it tells a planner which side to approach from). For refitting a
    reward head on a dataset's true states; the task's metric stays the cube-to-goal distance.

    Args:
        cube: the cube's position ``[*, 3]`` (m).
        fingers: the fingertips' positions ``[*, 3, 3]`` (m).
        weight: the fingertip term's weight.
        behind: measure the fingertip term to the point behind the cube.
        goal: the cube's goal ``(x, y)``.

    Returns:
        ``[*]``.

    Examples:
        >>> cube = torch.tensor([-0.02, 0.06, 0.0325])  # 10 cm from the goal (0.08, 0.06)
        >>> round(float(dense_push_reward(cube, cube.expand(3, 3))), 4)  # a fingertip at its centre
        -0.1
    """
    g = torch.tensor(goal, dtype=cube.dtype, device=cube.device)
    distance = (cube[..., :2] - g).norm(dim=-1)
    point = cube
    if behind:
        xy = behind_point(cube[..., :2], (g - cube[..., :2]) / (distance[..., None] + 1e-9))
        point = torch.cat([xy, torch.full_like(xy[..., :1], LOW)], -1)
    return -distance - weight * (fingers - point[..., None, :]).norm(dim=-1).amin(-1)
