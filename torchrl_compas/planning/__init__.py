"""Planning with a COMPAS world model: MPPI from imagined rewards, and the actor that encodes a
real env's pixels and plans in :class:`~torchrl_compas.envs.COMPASEnv`. CEM is TorchRL's
``torchrl.modules.planners.CEMPlanner``, used as is."""

from __future__ import annotations

from torchrl.modules.planners import CEMPlanner

from torchrl_compas.planning.control import TimedPolicy, control
from torchrl_compas.planning.mppi import ActionSequence, ReturnMPPIPlanner
from torchrl_compas.planning.policy import ObservationEncoder, ToEnvAction, planning_policy

__all__ = [
    "ActionSequence",
    "CEMPlanner",
    "ReturnMPPIPlanner",
    "ObservationEncoder",
    "TimedPolicy",
    "ToEnvAction",
    "control",
    "planning_policy",
]
