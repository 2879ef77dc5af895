"""TorchRL's ``WorldModelEnv``, made to run our world models and TorchRL's planners.

TorchRL 0.14.1's :class:`torchrl.envs.model_based.WorldModelEnv` has the right contract (a
``torchrl.modules.WorldModel``, the specs of a reference env, ``reset`` from an encoded latent,
``rollout`` in latent space) and two faults that stop it here:

1. **Its spec wiring fails for any non-scalar spec.** It expands the reference env's specs with
   ``spec.expand(batch_size)``, which a spec of shape ``[A]`` refuses (``expand`` wants the whole
   shape, ``[*batch_size, A]``): every env with an action vector fails at construction::

       WorldModelEnv(world_model, base_env)   # base_env.action_spec.shape == (9,)
       ValueError: The last 1 of the expanded shape torch.Size([1]) must match theshape of the ...

2. **Its steps keep the env's batch size**, so planners that add candidate dimensions to a
   batch-``[]`` env (TorchRL's ``CEMPlanner`` expands the state to ``[*batch, candidates]``) fail
   in ``_step_proc_data``: ``RuntimeError: shape '[1]' is invalid for input of size 8``.

:class:`TorchRLWorldModelEnv` subclasses it with both fixed (the whole specs expanded; each
step's output keeps the input's leading dimensions, done flags zero at those dimensions), and
batch size ``[]`` by default, as TorchRL's planners expect. Everything else is TorchRL's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.model_based import ModelBasedEnvBase, WorldModelEnv
from torchrl.modules import WorldModel


class TorchRLWorldModelEnv(WorldModelEnv):
    """A ``torchrl.modules.WorldModel`` stepped as an env, with TorchRL's ``WorldModelEnv``
    contract (see the module docstring for what differs).

    ``reset`` takes a tensordict holding the latent (``world_model.encode`` of a real
    observation); each ``step`` runs the world model's ``step`` (its dynamics and reward head)
    and exposes the next latent as the observation. Any leading batch is accepted at batch size
    ``[]``, so planners can add candidate dimensions.

    Args:
        world_model: e.g. :meth:`torchrl_compas.COMPASWorldModel.as_torchrl` (``decoder=False``
            for planning).
        base_env: a reference env whose action, reward and done specs are copied (it is not
            stepped).
        observation_spec: default: the latent keys the dynamics writes under ``"next"``
            (``slots [K, D]`` and, with token dynamics, ``tokens [N]``), their shapes read from
            ``base_env``'s fake observation (encoded once when it holds frames).
        batch_size: the env's batch size (default ``[]``).
        device: default ``base_env.device``.
        latent_key: the latent ``reset`` requires (default ``"slots"``).

    Examples:
        >>> from torchrl.data import Bounded, Composite, Unbounded
        >>> from torchrl.envs.model_based import WorldModelEnv
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> from torchrl_compas.envs import COMPASEnv
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), Bounded(-1.0, 1.0, shape=(9,))).eval()
        >>> frames = torch.zeros(2, 3, 16, 16, dtype=torch.uint8)
        >>> env = TorchRLWorldModelEnv(wm.as_torchrl(decoder=False), COMPASEnv(wm, frames))
        >>> isinstance(env, WorldModelEnv)
        True
        >>> start = wm.as_torchrl().encode(TensorDict(pixels=frames, batch_size=[2]))
        >>> env.rollout(3, tensordict=start.select("slots"))["next", "slots"].shape
        torch.Size([2, 3, 3, 16])
    """

    def __init__(
        self,
        world_model: WorldModel,
        base_env: EnvBase,
        *,
        observation_spec: TensorSpec | None = None,
        batch_size: torch.Size | tuple[int, ...] = (),
        device: torch.device | str | None = None,
        latent_key: NestedKey = "slots",
    ) -> None:
        batch_size = torch.Size(batch_size)
        device = base_env.device if device is None else device
        # WorldModelEnv.__init__ would expand the specs with batch_size alone (fault 1): its
        # parent's initialiser, then the same wiring with whole shapes
        ModelBasedEnvBase.__init__(
            self, world_model.step_module, device=device, batch_size=batch_size, allow_done_after_reset=True
        )
        self._world_model = world_model
        self.latent_key = latent_key
        lead = len(base_env.batch_size)

        def expanded(spec: TensorSpec) -> TensorSpec:
            return spec.expand(*batch_size, *spec.shape[lead:]).clone()

        self.action_spec = expanded(base_env.action_spec)
        self.reward_spec = expanded(base_env.reward_spec)
        self.done_spec = expanded(base_env.done_spec)
        if observation_spec is None:
            observation_spec = self._latent_spec(world_model, base_env, batch_size)
        self.observation_spec = observation_spec

    @staticmethod
    @torch.no_grad()
    def _latent_spec(world_model: WorldModel, base_env: EnvBase, batch_size: torch.Size) -> Composite:
        """Unbounded specs of the latent keys the dynamics writes under ``"next"``, shaped by
        encoding ``base_env``'s fake observation."""
        fake = base_env.fake_tensordict()
        lead = len(base_env.batch_size)
        latent = [
            k[1:] if len(k) > 2 else k[1] for k in map(_as_tuple, world_model.dynamics.out_keys) if k[0] == "next"
        ]
        if all(key in fake.keys(include_nested=True) for key in latent):  # base_env is itself imagined
            probe = fake
        elif all(key in fake.keys(include_nested=True) for key in world_model.encoder.in_keys):
            probe = world_model.encode(fake.clone())
        else:
            raise ValueError(
                f"base_env's observations hold neither the latent {latent} nor the encoder's inputs "
                f"{list(world_model.encoder.in_keys)}: pass observation_spec= (a Composite of the latent keys)."
            )
        specs = {}
        for key in latent:
            value = probe.get(key)
            specs[key] = Unbounded(shape=(*batch_size, *value.shape[lead:]), dtype=value.dtype)
        return Composite(specs, shape=batch_size)

    def _extra(self, tensordict: TensorDictBase) -> torch.Size:
        """The leading dimensions a planner added in front of the env's batch."""
        return tensordict.batch_size[: tensordict.batch_dims - len(self.batch_size)]

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        extra = self._extra(tensordict)
        out = self.world_model(tensordict.copy())
        next_td = out.get("next", default=None)
        result = TensorDict(batch_size=tensordict.batch_size, device=self.device)
        for key in self.observation_spec.keys(include_nested=True, leaves_only=True):
            value = None if next_td is None else next_td.get(key, default=None)
            if value is not None:
                result.set(key, value)
        for spec in (self.full_reward_spec, self.full_done_spec):  # what the model leaves out is zero
            for key in spec.keys(include_nested=True, leaves_only=True):
                value = None if next_td is None else next_td.get(key, default=None)
                result.set(key, spec[key].zero(extra) if value is None else value)
        return result

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is None or self.latent_key not in tensordict.keys(include_nested=True):
            return super()._reset(tensordict, **kwargs)  # TorchRL's message: reset needs the latent
        out = tensordict.copy()
        zero_done = self.full_done_spec.zero(self._extra(tensordict))
        for key in zero_done.keys(include_nested=True, leaves_only=True):
            out.set(key, zero_done.get(key))
        return out


def _as_tuple(key: NestedKey) -> tuple:
    return key if isinstance(key, tuple) else (key,)
