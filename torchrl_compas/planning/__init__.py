"""Planning with a COMPAS world model: MPPI and CEM from imagined rewards, beam search to a goal
image in slot space, and the actors that encode a real env's pixels (and a goal frame) and plan in
:class:`~torchrl_compas.envs.COMPASEnv`. CEM is TorchRL's ``torchrl.modules.planners.CEMPlanner``,
used as is, or :class:`ReturnCEMPlanner` where a planner should start at its previous plan with a
small std (TorchRL's always starts at mean 0, std 1); :func:`make_planner` builds any of them
from its name."""

from __future__ import annotations

from torchrl.modules.planners import CEMPlanner

from torchrl_compas.planning.control import TimedPolicy, control
from torchrl_compas.planning.factory import PLANNERS, make_planner
from torchrl_compas.planning.goal import GoalBeamPlanner, matched_distance
from torchrl_compas.planning.mppi import ActionSequence, ReturnCEMPlanner, ReturnMPPIPlanner
from torchrl_compas.planning.policy import (
    GoalEncoder,
    ObservationEncoder,
    ToEnvAction,
    goal_planning_policy,
    planning_policy,
)

__all__ = [
    "PLANNERS",
    "ActionSequence",
    "CEMPlanner",
    "GoalBeamPlanner",
    "GoalEncoder",
    "ReturnCEMPlanner",
    "ReturnMPPIPlanner",
    "ObservationEncoder",
    "TimedPolicy",
    "ToEnvAction",
    "control",
    "goal_planning_policy",
    "make_planner",
    "matched_distance",
    "planning_policy",
]
