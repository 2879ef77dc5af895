"""Act in a subspace of a bounded action: some dimensions free, the others held at fixed values."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite
from torchrl.envs.transforms import Transform


class ActionSubspace(Transform):
    """An env transform whose outer action ``[*, F]`` holds the ``free`` dimensions of the
    wrapped env's ``Bounded`` action ``[*, A]``; the other ``A - F`` dimensions are written with
    ``fixed``'s values. Wrap an imagined env (a planner then searches ``F`` dimensions, not
    ``A``) and the real env with the same transform, so that both read the planner's actions
    alike.

    As with TorchRL's other inverse transforms, the wrapped env receives the full action and the
    caller's tensordict keeps the outer one.

    Args:
        free: the free dimensions of the last action axis (distinct, each in ``[0, A)``).
        fixed: ``[A]``, the values of the held dimensions (the entries at ``free`` are ignored).
        action_key: the action's key.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> t = ActionSubspace([0, 2], torch.tensor([0.0, 0.5, 0.0, -1.0]))
        >>> t.full_action(torch.tensor([[0.1, 0.2]]))
        tensor([[ 0.1000,  0.5000,  0.2000, -1.0000]])
    """

    def __init__(self, free: Sequence[int], fixed: torch.Tensor, action_key: NestedKey = "action") -> None:
        fixed = torch.as_tensor(fixed, dtype=torch.float32)
        if fixed.ndim != 1:
            raise ValueError(f"fixed must be one action [A]; got shape {tuple(fixed.shape)}.")
        free = [int(i) for i in free]
        if not free or len(set(free)) != len(free) or not all(0 <= i < fixed.numel() for i in free):
            raise ValueError(f"free must list distinct dimensions in [0, {fixed.numel()}); got {free}.")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.register_buffer("free", torch.tensor(free, dtype=torch.long))
        self.register_buffer("fixed", fixed)

    def full_action(self, action: torch.Tensor) -> torch.Tensor:
        """The outer action ``[*, F]`` -> the wrapped env's ``[*, A]``."""
        if action.shape[-1] != self.free.numel():
            raise ValueError(f"ActionSubspace reads actions [*, {self.free.numel()}]; got {tuple(action.shape)}.")
        full = self.fixed.to(device=action.device, dtype=action.dtype).expand(*action.shape[:-1], -1).clone()
        full[..., self.free.to(action.device)] = action
        return full

    def _inv_apply_transform(self, action: torch.Tensor) -> torch.Tensor:
        return self.full_action(action)

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        input_spec = input_spec.clone()
        key = ("full_action_spec", *_as_tuple(self.in_keys_inv[0]))
        spec = input_spec[key]
        if not isinstance(spec, Bounded):
            raise TypeError(f"ActionSubspace needs a Bounded action spec; got {type(spec).__name__}.")
        if spec.shape[-1] != self.fixed.numel():
            raise ValueError(f"fixed holds {self.fixed.numel()} values; the env's action has {spec.shape[-1]}.")
        free = self.free.to(spec.device)
        input_spec[key] = Bounded(
            spec.space.low[..., free], spec.space.high[..., free], shape=(*spec.shape[:-1], free.numel()),
            device=spec.device, dtype=spec.dtype,
        )  # fmt: skip
        return input_spec


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else tuple(key)
