"""The interface every world model of this library offers: :class:`SlotWorldModel`.

COMPAS (:class:`~torchrl_compas.COMPASWorldModel`) and the C-SWM baselines
(:class:`~torchrl_compas.baselines.CSWMWorldModel`) both implement it, so one evaluation harness,
one report writer, one planner env and one training helper serve every model. What differs
between models is stated as capabilities, never probed with ``hasattr``:

- :attr:`~SlotWorldModel.has_decoder`: ``decode(tokens)`` turns tokens into frames (COMPAS);
- :attr:`~SlotWorldModel.predicts_tokens`: a step writes the next frame's tokens
  (``("next", keys.tokens)`` is among the transition's ``out_keys``), so predicted frames exist
  (COMPAS with token dynamics; not its slot-space head, not C-SWM);
- :attr:`~SlotWorldModel.has_slot_masks`: ``encode`` writes masks ``[*, K, N]`` at
  ``keys.slot_attention`` (slot attention; C-SWM's object feature maps).

Dimensions: K slots (objects), D slot width, A action size, N tokens (or feature-map cells) per
frame, k rollout steps.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, OneHot, TensorSpec

from torchrl_compas.keys import NEXT, COMPASKeys


def action_size_from_spec(action_spec: TensorSpec | int) -> tuple[int, bool]:
    """``(A, discrete)`` for a one-hot or continuous action spec (or a plain size, continuous): what
    every world model of the library takes as its action."""
    if isinstance(action_spec, int) and not isinstance(action_spec, bool):
        if action_spec <= 0:
            raise ValueError(f"action size must be a positive int; got {action_spec}.")
        return action_spec, False
    if isinstance(action_spec, Categorical) and not isinstance(action_spec, OneHot):
        raise ValueError(
            f"COMPAS takes one-hot actions [*, A]; got a Categorical action spec with "
            f"n={action_spec.space.n}. Build the env with one-hot actions "
            f"(GymEnv(..., categorical_action_encoding=False), the default) or pass "
            f"OneHot({action_spec.space.n})."
        )
    if not isinstance(action_spec, TensorSpec) or len(action_spec.shape) == 0:
        raise ValueError(
            f"action_spec must be a TensorSpec with shape [..., A] (OneHot for discrete actions, "
            f"Bounded/Unbounded for continuous ones) or an int A; got {action_spec!r}."
        )
    size = int(action_spec.shape[-1])
    if size < 1:
        raise ValueError(f"action_spec has {size} actions ({action_spec!r}); a world model needs at least one.")
    return size, isinstance(action_spec, OneHot)


@runtime_checkable
class SlotWorldModel(Protocol):
    """A world model over slots: frames -> slots, (slots, action) -> next slots, k-step rollouts.

    Attributes:
        keys: the keys it reads and writes.
        action_size: ``A``.
        discrete: whether actions are one-hot ``[*, A]``.
        config: its configuration dataclass.
        has_decoder: :meth:`decode` is available.
        has_slot_masks: :meth:`encode` writes ``keys.slot_attention``.
        predicts_tokens: :meth:`step` writes the next frame's tokens.

    Examples:
        >>> from torchrl.data import OneHot
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> from torchrl_compas.baselines import CSWMConfig, make_cswm_world_model
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
        >>> isinstance(wm, SlotWorldModel), wm.has_decoder, wm.predicts_tokens
        (True, True, True)
        >>> cswm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
        >>> isinstance(cswm, SlotWorldModel), cswm.has_decoder, cswm.predicts_tokens
        (True, False, False)
    """

    keys: COMPASKeys
    action_size: int
    discrete: bool
    config: Any
    has_decoder: bool
    has_slot_masks: bool

    @property
    def predicts_tokens(self) -> bool: ...

    def encode(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``slots [*, K, D]`` (and tokens, masks) from ``keys.pixels`` (in place)."""
        ...

    def encode_pixels(
        self, pixels: torch.Tensor, generator: torch.Generator | int | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor]:
        """``pixels [*, C, H, W]`` -> ``(tokens [*, N] or None, slots [*, K, D])``."""
        ...

    def fixed_slot_init(self, seed: int) -> AbstractContextManager[None]:
        """Within the block, encoding is a function of the frame alone (one slot
        initialisation drawn from ``seed``); a no-op for deterministic encoders."""
        ...

    def step(self, slots: torch.Tensor, action: torch.Tensor) -> TensorDictBase:
        """One transition: ``slots [*, K, D]``, ``action [*, A]`` -> the ``("next", ...)``
        tensordict ``[*]`` (``slots``, ``reward``, and ``tokens`` when :attr:`predicts_tokens`)."""
        ...

    def rollout(self, tensordict: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """``k`` steps from ``slots`` (or ``pixels``, encoded first) and ``actions [*, k, A]``:
        a tensordict ``[*, k]``."""
        ...

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """``tokens [*, N]`` -> frames ``[*, C, H, W]`` in ``[0, 1]`` (when :attr:`has_decoder`)."""
        ...

    def compile_networks(self, **kwargs: Any) -> None:
        """``torch.compile`` the networks a training step runs (in place)."""
        ...

    def train(self, mode: bool = True) -> Any: ...

    def eval(self) -> Any: ...


def step_through(world_model: SlotWorldModel, slots: torch.Tensor, action: torch.Tensor) -> TensorDictBase:
    """What :meth:`SlotWorldModel.step` does for the ``WorldModelWrapper`` models: call the world
    model on ``slots [*, K, D]`` and ``action [*, A]`` at its keys and return the ``("next", ...)``
    tensordict ``[*]``."""
    keys = world_model.keys
    td = TensorDict({keys.slots: slots, keys.action: action}, batch_size=slots.shape[:-2], device=slots.device)
    return world_model(td).get(NEXT)


def roll_out(
    world_model: SlotWorldModel, tensordict: TensorDictBase, actions: torch.Tensor, *, on_step=None
) -> TensorDictBase:
    """The one k-step loop behind every world model's ``rollout`` (and, one step at a time,
    :class:`~torchrl_compas.envs.COMPASEnv`): encode ``pixels`` when the tensordict has no
    ``slots``, then apply ``actions[..., j, :]`` at step j with :meth:`SlotWorldModel.step`
    (``on_step(out)`` may add to each step's output). Returns the stacked ``("next", ...)``
    outputs ``[*, k]``."""
    keys = world_model.keys
    if keys.slots not in tensordict.keys(include_nested=True):
        tensordict = world_model.encode(tensordict.copy())
    slots = tensordict.get(keys.slots)
    lead = slots.shape[:-2]
    if actions.ndim != len(lead) + 2 or actions.shape[: len(lead)] != lead:
        raise ValueError(
            f"actions must have shape {list(lead)} + [k, {world_model.action_size}] to roll out from "
            f"slots {list(slots.shape)}; got {list(actions.shape)}."
        )
    steps = []
    for j in range(actions.shape[len(lead)]):
        out = world_model.step(slots, actions.select(len(lead), j))
        if on_step is not None:
            on_step(out)
        steps.append(out)
        slots = out.get(keys.slots)
    return torch.stack(steps, dim=len(lead))
