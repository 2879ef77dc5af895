"""A planning actor for a real env: encode its pixels, plan in imagination, act."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec

from torchrl_compas.envs.compas_env import COMPASEnv


class ObservationEncoder(TensorDictModuleBase):
    """Writes the planning env's observations (``slots``, and ``tokens`` for token dynamics)
    from a real observation's ``pixels``, with the planning env's seeded slot initialisation."""

    def __init__(self, env: COMPASEnv) -> None:
        super().__init__()
        self.env = env
        keys = env.keys
        self.in_keys = [keys.pixels]
        self.out_keys = [keys.slots] + ([keys.tokens] if env.token_dynamics else [])

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.env.keys
        tokens, slots = self.env.encode_pixels(tensordict.get(keys.pixels))
        tensordict.set(keys.slots, slots)
        if self.env.token_dynamics:
            tensordict.set(keys.tokens, tokens)
        return tensordict


class GoalEncoder(TensorDictModuleBase):
    """Writes the goal slots ``[*, K, D]`` at ``out_key`` from a goal frame at ``in_key``, with
    :meth:`~torchrl_compas.envs.COMPASEnv.encode_goal` (comparable with imagined slots)."""

    def __init__(self, env: COMPASEnv, in_key: NestedKey = "goal_pixels", out_key: NestedKey = "goal_slots") -> None:
        super().__init__()
        self.env = env
        self.in_keys, self.out_keys = [in_key], [out_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        goal = tensordict.get(self.in_keys[0], None)
        if goal is None:
            raise ValueError(f"GoalEncoder reads the goal frame at {self.in_keys[0]!r}; the tensordict has none.")
        tensordict.set(self.out_keys[0], self.env.encode_goal(goal))
        return tensordict


class ToEnvAction(TensorDictModuleBase):
    """Maps the planner's float action to the real env's: the one-hot of the argmax for a
    discrete world model, unchanged otherwise; with the real env's ``action_spec``, projected
    into it and cast to its dtype (e.g. a bool ``OneHot``), so that ``action_spec.is_in`` holds."""

    def __init__(self, env: COMPASEnv, action_key: NestedKey = "action", action_spec: TensorSpec | None = None) -> None:
        super().__init__()
        self.env = env
        self.action_key = action_key
        self.action_spec = action_spec
        self.in_keys = [action_key]
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if self.env.world_model.discrete:
            action = self.env.model_action(action)  # float one-hot [*, A]
        if self.action_spec is not None:
            if not self.env.world_model.discrete:
                action = self.action_spec.project(action.to(self.action_spec.dtype))
            action = action.to(device=self.action_spec.device, dtype=self.action_spec.dtype)
        tensordict.set(self.action_key, action)
        return tensordict


def planning_policy(
    env: COMPASEnv, planner: TensorDictModuleBase, action_spec: TensorSpec | None = None
) -> TensorDictSequential:
    """``pixels -> slots (-> tokens) -> planned action``: a policy for a real env's collector.

    Pass the real env's ``action_spec`` to get actions in its dtype and bounds (a bool
    ``OneHot`` for our discrete envs). TorchRL 0.14.1's ``Collector`` warns when a module policy
    runs in an env without ``is_init``; our envs write it themselves
    (:class:`~torchrl_compas.envs.init_flag.InitFlag`), so ``Collector(real_env, policy)`` builds
    silently. For another env, pass ``auto_register_policy_transforms=False``: this policy keeps
    no recurrent state.
    """
    return TensorDictSequential(ObservationEncoder(env), planner, ToEnvAction(env, action_spec=action_spec))


def goal_planning_policy(
    env: COMPASEnv,
    planner: TensorDictModuleBase,
    action_spec: TensorSpec | None = None,
    *,
    goal_pixels_key: NestedKey = "goal_pixels",
    goal_slots_key: NestedKey = "goal_slots",
) -> TensorDictSequential:
    """``(pixels, goal pixels) -> (slots, goal slots) -> planned action``, for a goal planner
    such as :class:`~torchrl_compas.planning.GoalBeamPlanner` (which reads ``goal_slots_key``)."""
    return TensorDictSequential(
        ObservationEncoder(env),
        GoalEncoder(env, goal_pixels_key, goal_slots_key),
        planner,
        ToEnvAction(env, action_spec=action_spec),
    )
