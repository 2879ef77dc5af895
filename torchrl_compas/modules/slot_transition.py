"""TensorDict wrapper of the slot-space dynamics head."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas import keys as K
from torchrl_compas._checks import check_action, fold, get_key, unfold
from torchrl_compas.keys import next_key
from torchrl_compas.models.slot_dynamics import SlotDynamics


class SlotSpaceTransition(TensorDictModuleBase):
    """(slots_t, a_t) -> slots_t+1 directly in slot space, no token decoding.

    Reads ``slots [*, K, D]`` and ``action [*, A]``; writes ``("next", slots) [*, K, D]``. With
    :class:`~torchrl_compas.models.SlotDynamics` it takes the place of
    :class:`~torchrl_compas.modules.transition.COMPASTransition` in the world model when
    ``COMPASConfig.dynamics.kind == "slots"`` (or when passed as ``transition=`` to
    :func:`~torchrl_compas.make_compas_world_model`); the C-SWM baselines wrap their GNN in it.

    Args:
        dynamics: any network ``(slots [B, K, D], action [B, A]) -> next slots [B, K, D]`` with
            an ``action_dim`` attribute (``A``).
        slots_key: the slots read (the output is ``("next", slots_key)``).
        action_key: the action read.
    """

    def __init__(
        self, dynamics: SlotDynamics, *, slots_key: NestedKey = K.SLOTS, action_key: NestedKey = K.ACTION
    ) -> None:
        super().__init__()
        self.dynamics = dynamics
        self.slots_key, self.action_key = slots_key, action_key
        self.in_keys = [slots_key, action_key]
        self.out_keys = [next_key(slots_key)]

    def step(self, slots: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``slots [*, K, D]``, ``action [*, A]`` -> next slots ``[*, K, D]``."""
        flat, lead = fold(slots, 2)
        a = check_action(action, self.dynamics.action_dim, lead).reshape(-1, self.dynamics.action_dim)
        return unfold(self.dynamics(flat, a), lead)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        slots = get_key(tensordict, self.slots_key, "slots [*, K, D]")
        action = get_key(tensordict, self.action_key, "action [*, A]")
        tensordict.set(next_key(self.slots_key), self.step(slots, action))
        return tensordict
