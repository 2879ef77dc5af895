"""A planning actor for a real env: encode its pixels, plan in imagination, act."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from tensordict.utils import NestedKey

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


class ToEnvAction(TensorDictModuleBase):
    """Maps the planner's float action to the real env's: the float one-hot of the argmax for a
    discrete world model (cast it if the env wants another dtype), unchanged otherwise."""

    def __init__(self, env: COMPASEnv, action_key: NestedKey = "action") -> None:
        super().__init__()
        self.env = env
        self.action_key = action_key
        self.in_keys = [action_key]
        self.out_keys = [action_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if self.env.world_model.discrete:
            action = self.env.model_action(action)  # float one-hot [*, A]
        tensordict.set(self.action_key, action)
        return tensordict


def planning_policy(env: COMPASEnv, planner: TensorDictModuleBase) -> TensorDictSequential:
    """``pixels -> slots (-> tokens) -> planned action``: a policy for a real env's collector."""
    return TensorDictSequential(ObservationEncoder(env), planner, ToEnvAction(env))
