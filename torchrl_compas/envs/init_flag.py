"""``is_init`` written by the env itself: what TorchRL's ``InitTracker`` adds, without a transform layer.

TorchRL 0.14's collectors warn (``FutureWarning``) when a module policy runs in an env without
``is_init``, and from 0.15 append an ``InitTracker`` to such an env. Our envs carry the flag
natively, so a ``Collector`` with a planning policy builds as is; datasets do not store it
(:func:`torchrl_compas.data.collect_dataset` drops it).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical

IS_INIT = "is_init"


def init_flag_spec(shape: torch.Size | tuple[int, ...], device: torch.device | str | None = None) -> Categorical:
    """The ``is_init`` spec ``InitTracker`` declares: ``bool`` of the done entries' shape (``[*batch, 1]``)."""
    return Categorical(2, shape=shape, dtype=torch.bool, device=device)


class InitFlag:
    """Mixin for an ``EnvBase`` subclass (placed before it): ``is_init`` ``bool [*batch, 1]`` is True
    in the observation a reset returns and False in every step's.

    For ``GymEnv`` subclasses, which build their specs in ``_make_specs``; the spec is the one
    :func:`init_flag_spec` gives.
    """

    def _make_specs(self, env, batch_size=None) -> None:
        super()._make_specs(env, batch_size=batch_size)
        self.observation_spec[IS_INIT] = init_flag_spec(self.full_done_spec["done"].shape, self.device)

    def _init_flag(self, value: bool) -> torch.Tensor:
        shape = self.full_done_spec["done"].shape
        return torch.full(shape, value, dtype=torch.bool, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        out = super()._reset(tensordict, **kwargs)
        out.set(IS_INIT, self._init_flag(True))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super()._step(tensordict)
        out.set(IS_INIT, self._init_flag(False))
        return out
