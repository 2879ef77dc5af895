"""Goal-image planning in slot space: reach the scene of a goal frame with discrete actions.

The cost of an imagined state is the Hungarian-matched distance between its slots and the goal
frame's slots (the distance of the ranking protocol, :mod:`torchrl_compas.metrics.matching`); no
reward head is needed. :class:`GoalBeamPlanner` searches action sequences breadth first with a
beam and returns the first action of the sequence whose imagined slots come closest to the goal
(the shortest such sequence on ties), for model-predictive control: act, observe, plan again.

Dimensions: K slots, D slot width, A actions, W beam width, H planning horizon.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase
from torchrl.modules.planners import MPCPlannerBase

from torchrl_compas.metrics.matching import assignment, pairwise_cost


def matched_distance(slots: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Hungarian-matched distance ``sum_k mean_d (goal_k - slots_pi(k))^2`` of every set of
    ``slots [*, K, D]`` to ``goal [K, D]`` (or ``[*, K, D]``): ``[*]``.

    Examples:
        >>> goal = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
        >>> matched_distance(goal.flip(0)[None], goal)  # the same set in another order
        tensor([0.])
    """
    if slots.ndim < 2 or goal.shape[-2:] != slots.shape[-2:]:
        raise ValueError(f"slots [*, K, D] and goal [K, D] must agree in K and D; got {list(slots.shape)} "
                         f"and {list(goal.shape)}.")  # fmt: skip
    lead = slots.shape[:-2]
    k, d = slots.shape[-2:]
    goal = goal.expand_as(slots).reshape(-1, k, d)
    cost = pairwise_cost(goal.to(slots.dtype), slots.reshape(-1, k, d))
    return assignment(cost)[0].view(lead)


class GoalBeamPlanner(MPCPlannerBase):
    """Beam search to a goal in slot space, over the one-hot actions of a model-based env.

    At depth 1 every action is imagined from the current state; at each further depth the
    ``beam_width`` imagined states closest to the goal are expanded by every action, up to
    ``planning_horizon``. The planner returns the one-hot first action of the imagined sequence
    with the smallest :func:`matched_distance` to the goal slots, read from the tensordict at
    ``goal_key`` (``[K, D]``); a deeper sequence must be closer by more than ``tolerance`` (relative)
    to win, so that the shortest of equally good sequences is taken.

    The env steps batches of any size (e.g. :class:`~torchrl_compas.envs.COMPASEnv`, where an
    action is the one-hot of its argmax); its observations hold the slots at ``slots_key``.

    Args:
        env: the model-based env to imagine in; its action spec has shape ``[A]``.
        planning_horizon: ``H``, the deepest sequence searched.
        beam_width: ``W``, states kept per depth (``A ** H`` sequences when ``W >= A ** (H - 1)``:
            exhaustive).
        goal_key: where the goal slots are read.
        slots_key: the slots in the env's observations.
        tolerance: relative margin a deeper sequence needs to replace a shallower one.
        action_key: the action key.

    Examples:
        >>> from torchrl_compas.planning.goal import GoalBeamPlanner
        >>> # see tests/planning/test_goal.py: a toy grid world whose slots are the objects' cells
    """

    def __init__(
        self,
        env: EnvBase,
        planning_horizon: int = 3,
        beam_width: int = 16,
        *,
        goal_key: NestedKey = "goal_slots",
        slots_key: NestedKey = "slots",
        tolerance: float = 1e-3,
        action_key: NestedKey = "action",
    ) -> None:
        super().__init__(env=env, action_key=action_key)
        for name, value in (("planning_horizon", planning_horizon), ("beam_width", beam_width)):
            if isinstance(value, bool) or int(value) != value or int(value) < 1:
                raise ValueError(f"{name} must be an int >= 1; got {value!r}.")
        if len(self.action_spec.shape) != 1:
            raise ValueError(
                f"GoalBeamPlanner enumerates one-hot actions [A]; the env's action spec has shape "
                f"{list(self.action_spec.shape)}."
            )
        if not tolerance >= 0:
            raise ValueError(f"tolerance must be >= 0; got {tolerance}.")
        self.planning_horizon = int(planning_horizon)
        self.beam_width = int(beam_width)
        self.goal_key = goal_key
        self.slots_key = slots_key
        self.tolerance = float(tolerance)
        self.planning_action_key = action_key
        self.in_keys = list(self.in_keys) + [goal_key]
        self.last_plan: dict[str, torch.Tensor | float | int] = {}
        """After each call: ``actions`` (int64 ``[h]``, the best sequence), ``distance`` (its
        imagined distance to the goal) and ``imagined`` (the env's ``("next", ...)`` outputs
        along it, a tensordict ``[h]``: slots, and tokens or pixels when the env has them)."""

    def planning(self, tensordict: TensorDictBase) -> torch.Tensor:
        if tensordict.batch_size != torch.Size([]):
            raise ValueError(
                f"GoalBeamPlanner plans for one state at a time (batch size []); got {list(tensordict.batch_size)}."
            )
        goal = tensordict.get(self.goal_key, None)
        if goal is None:
            raise ValueError(f"GoalBeamPlanner reads the goal slots at {self.goal_key!r}; the tensordict has none.")
        a = self.action_spec.shape[-1]
        eye = torch.eye(a, device=goal.device)
        obs_keys = list(self.env.observation_spec.keys(True, True))
        frontier = tensordict.select(*obs_keys).unsqueeze(0)  # [1]
        levels: list[tuple[TensorDictBase, torch.Tensor]] = []  # per depth: imagined states, kept indices
        best: tuple[float, int, int] | None = None  # (distance, depth, index at that depth)
        for depth in range(self.planning_horizon):
            n = frontier.batch_size[0]
            expanded = frontier.unsqueeze(1).expand(n, a).reshape(n * a).clone()
            expanded.set(self.planning_action_key, eye.repeat(n, 1))
            nxt = self.env.step(expanded).get("next")  # [n * A]: state j came from frontier j // A, action j % A
            cost = matched_distance(nxt.get(self.slots_key), goal)
            i = int(cost.argmin())
            c = float(cost[i])
            if best is None or c < best[0] * (1.0 - self.tolerance) - 1e-12:
                best = (c, depth, i)
            keep = cost.argsort()[: self.beam_width]
            levels.append((nxt, keep))
            frontier = nxt.select(*obs_keys)[keep]
        distance, depth, i = best
        actions, states = [], []
        for d in range(depth, -1, -1):  # follow the back-pointers to the root
            nxt, _ = levels[d]
            actions.append(i % a)
            states.append(nxt[i])
            if d:
                i = int(levels[d - 1][1][i // a])
        actions.reverse()
        states.reverse()
        self.last_plan = {
            "actions": torch.tensor(actions, dtype=torch.long),
            "distance": distance,
            "imagined": torch.stack(states),
        }
        return eye[actions[0]]
