"""Our world models through TorchRL's own world-model API, ``torchrl.modules.WorldModel``.

TorchRL 0.14 composes a world model from TensorDict modules: an ``encoder`` (observation ->
latent), ``dynamics`` (latent, action -> ``("next", latent)``), a ``reward_head`` and an optional
``decoder``, with ``encode`` / ``step`` / ``decode`` shortcuts; imagined rollouts belong to a
``WorldModelEnv``. :func:`as_torchrl_world_model` builds that view of a
:class:`~torchrl_compas.protocol.SlotWorldModel` from the model's own modules (every parameter
shared): the latent is the slots, so ``encode`` writes the same ``tokens`` and ``slots`` as the
model's :meth:`~torchrl_compas.protocol.SlotWorldModel.encode`, ``step`` is its transition and
reward head, and ``decode`` turns ``tokens`` into frames.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.modules import WorldModel

from torchrl_compas._checks import get_key

if TYPE_CHECKING:
    from torchrl_compas.protocol import SlotWorldModel


class EncodeModule(TensorDictModuleBase):
    """A world model's :meth:`~torchrl_compas.protocol.SlotWorldModel.encode` as a TensorDict
    module: ``pixels [*, 3, H, W]`` -> ``slots [*, K, D]`` (and ``tokens [*, N]``, the slot masks;
    ``out_keys`` lists what the model writes)."""

    def __init__(self, world_model: SlotWorldModel, out_keys: list) -> None:
        super().__init__()
        self.world_model = world_model
        self.in_keys = [world_model.keys.pixels]
        self.out_keys = list(out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self.world_model.encode(tensordict)


class DecodeModule(TensorDictModuleBase):
    """A world model's :meth:`~torchrl_compas.protocol.SlotWorldModel.decode` as a TensorDict
    module: ``tokens [*, N]`` -> frames ``[*, 3, H, W]`` in ``[0, 1]`` at ``keys.reconstruction``."""

    def __init__(self, world_model: SlotWorldModel) -> None:
        super().__init__()
        self.world_model = world_model
        keys = world_model.keys
        self.in_keys = [keys.tokens]
        self.out_keys = [keys.reconstruction]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.world_model.keys
        tokens = get_key(tensordict, keys.tokens, "tokens [*, N]")
        tensordict.set(keys.reconstruction, self.world_model.decode(tokens))
        return tensordict


def as_torchrl_world_model(
    world_model: SlotWorldModel, encoder: TensorDictModuleBase, *, decoder: bool = True
) -> WorldModel:
    """``world_model`` as a ``torchrl.modules.WorldModel`` over slots.

    Args:
        world_model: a COMPAS or C-SWM world model (a ``WorldModelWrapper``: its transition and
            reward operators become ``dynamics`` and ``reward_head``).
        encoder: the TensorDict module ``pixels -> slots, ...`` (the model's own encoding).
        decoder: add :class:`DecodeModule` (only for a model with ``has_decoder``). TorchRL runs
            the decoder in every ``step`` too (on the current ``tokens``), so leave it out for
            planning, where nothing reads the frames.

    Raises:
        ValueError: ``decoder`` for a model without a decoder.
    """
    if decoder and not world_model.has_decoder:
        raise ValueError(
            f"{type(world_model).__name__} has no decoder (it predicts slots, not frames): pass decoder=False."
        )
    return WorldModel(
        encoder,
        world_model.get_transition_model_operator(),
        world_model.get_reward_operator(),
        decoder=DecodeModule(world_model) if decoder else None,
    )
