"""Imagination in a COMPAS world model as a TorchRL model-based env (for planners).

It subclasses ``ModelBasedEnvBase`` directly and takes our world models as they are (frames to
reset from, float actions for discrete models). TorchRL's own ``WorldModelEnv`` contract, over
``world_model.as_torchrl()``, is :class:`~torchrl_compas.envs.TorchRLWorldModelEnv`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase

from torchrl_compas.protocol import SlotWorldModel


class COMPASEnv(ModelBasedEnvBase):
    """A COMPAS world model stepped as an env: batch size ``[]``, so that planners can add
    candidate dimensions (any leading batch is accepted).

    - **Reset** encodes a real observation: the ``pixels`` of the tensordict passed to
      ``reset``, else one of ``observations`` (frames ``[P, 3, H, W]``, drawn with the env's
      seed). A tensordict that already holds ``slots`` is kept as it is.
    - **Step** is one :meth:`~torchrl_compas.protocol.SlotWorldModel.step` of the world model
      (its transition, token space or the slot-space head, and its reward head): the same step
      that ``rollout`` repeats. Observations: ``slots [K, D]``, ``tokens [N]`` (when the world
      model ``predicts_tokens``) and, with ``decode_pixels``, ``pixels [3, H, W]`` float in ``[0, 1]``.
    - **Actions** are a float ``Bounded`` vector for planners: for a discrete world model
      ``Bounded(0, 1, [A])`` mapped to the one-hot of its argmax; for a continuous one the given
      ``action_spec`` (default ``Bounded(-1, 1, [A])``).
    - Never done: planning horizons are the planner's.
    - Deterministic given the seed: encodings start from seeded slots, and imagined tokens are
      re-encoded from one fixed slot initialisation (as in evaluation); token decoding is greedy
      unless the world model's transition says otherwise.

    Args:
        world_model: a :class:`~torchrl_compas.COMPASWorldModel` (any transition).
        observations: frames to reset from when ``reset`` gets none (``uint8`` or float).
        action_spec: the continuous action spec (default ``Bounded(-1, 1, [A])``).
        decode_pixels: also decode every imagined frame (token dynamics only).
        seed: seeds the reset draws and the slot initialisation of encodings.
        device: where the model runs.

    Examples:
        >>> from torchrl.data import OneHot
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
        >>> env = COMPASEnv(wm, torch.randint(0, 256, (4, 3, 16, 16), dtype=torch.uint8), seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "slots"].shape
        torch.Size([3, 3, 16])
    """

    def __init__(
        self,
        world_model: SlotWorldModel,
        observations: torch.Tensor | None = None,
        *,
        action_spec: TensorSpec | None = None,
        decode_pixels: bool = False,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        super().__init__(world_model, device=device, batch_size=torch.Size([]))
        cfg = world_model.config
        keys = world_model.keys
        self.keys = keys
        self.token_dynamics = world_model.predicts_tokens  # read from the transition's out_keys
        if decode_pixels and not (self.token_dynamics and world_model.has_decoder):
            raise ValueError("decode_pixels=True needs token dynamics; this world model steps in slot space.")
        self.decode_pixels = decode_pixels
        self.observations = observations
        a = world_model.action_size
        if action_spec is None:
            low = 0.0 if world_model.discrete else -1.0
            action_spec = Bounded(low, 1.0, shape=(a,), dtype=torch.float32)
        if tuple(action_spec.shape) != (a,):
            raise ValueError(
                f"action_spec must have shape [{a}] (the world model's action size); got {list(action_spec.shape)}."
            )
        k, d = cfg.slots.num_slots, cfg.slots.slot_dim
        t = cfg.tokenizer
        obs = {keys.slots: Unbounded(shape=(k, d), dtype=torch.float32)}
        if self.token_dynamics:
            obs[keys.tokens] = Bounded(0, t.vocab_size - 1, shape=(t.num_tokens,), dtype=torch.int64)
        if decode_pixels:
            obs[keys.pixels] = Bounded(0.0, 1.0, shape=(t.channels, t.image_size, t.image_size), dtype=torch.float32)
        self.observation_spec = Composite(obs)
        self.action_spec = action_spec.to(self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(1,), dtype=torch.bool),
            terminated=Categorical(2, shape=(1,), dtype=torch.bool),
        )
        self._set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = 0 if seed is None else int(seed)
        self._rng = torch.Generator().manual_seed(self._seed)

    # --------------------------------------------------------------------------- helpers
    @torch.no_grad()
    def encode_pixels(self, pixels: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
        """A real observation ``pixels [*, 3, H, W]`` -> ``(tokens [*, N], slots [*, K, D])``,
        slot attention started from the env's seed (what ``reset`` and the planning actor use)."""
        return self.world_model.encode_pixels(pixels.to(self.device), generator=self._seed)

    @torch.no_grad()
    def encode_goal(self, pixels: torch.Tensor) -> torch.Tensor:
        """A goal frame ``pixels [*, 3, H, W]`` -> ``slots [*, K, D]``, encoded as imagined frames
        are re-encoded (one fixed slot initialisation), so that they compare with imagined slots."""
        with self.world_model.fixed_slot_init(self._seed + 1):
            return self.world_model.encode_pixels(pixels.to(self.device))[1]

    def model_action(self, action: torch.Tensor) -> torch.Tensor:
        """The world model's action for a planner's float action ``[*, A]`` (one-hot of the
        argmax for discrete models)."""
        if self.world_model.discrete:  # any dtype: float scores, or a bool one-hot after set_specs_from_env
            return torch.nn.functional.one_hot(action.float().argmax(-1), action.shape[-1]).to(torch.float32)
        return action.to(torch.float32)

    def _done(self, shape: torch.Size) -> dict:
        false = torch.zeros(*shape, 1, dtype=torch.bool, device=self.device)
        return {"done": false, "terminated": false.clone()}

    def _observation(self, slots: torch.Tensor, tokens: torch.Tensor | None) -> dict:
        out = {self.keys.slots: slots}
        if self.token_dynamics:
            out[self.keys.tokens] = tokens
        if self.decode_pixels:
            out[self.keys.pixels] = self.world_model.decode(tokens)
        return out

    # ------------------------------------------------------------------------------ env API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        keys = self.keys
        if tensordict is not None and keys.slots in tensordict.keys(include_nested=True):
            slots = tensordict.get(keys.slots)
            tokens = tensordict.get(keys.tokens, None)
            lead = slots.shape[:-2]
        else:
            pixels = None if tensordict is None else tensordict.get(keys.pixels, None)
            if pixels is None:
                if self.observations is None:
                    raise ValueError(
                        "COMPASEnv.reset needs a real observation: pass a tensordict with "
                        f"{keys.pixels!r} (or {keys.slots!r}), or build the env with observations=frames."
                    )
                i = torch.randint(0, self.observations.shape[0], (), generator=self._rng)
                pixels = self.observations[i]
            lead = pixels.shape[:-3]
            tokens, slots = self.encode_pixels(pixels)
        if self.token_dynamics and tokens is None:
            raise ValueError(f"reset from {keys.slots!r} needs {keys.tokens!r} too (token dynamics observe tokens).")
        return TensorDict({**self._observation(slots, tokens), **self._done(lead)}, batch_size=lead, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.keys
        slots = tensordict.get(keys.slots)
        lead = slots.shape[:-2]
        action = self.model_action(tensordict.get(self.action_key))
        # re-encoding imagined tokens: one fixed slot initialisation, as in evaluation
        with self.world_model.fixed_slot_init(self._seed + 1), torch.no_grad():
            out = self.world_model.step(slots, action)
        tokens = out.get(keys.tokens, None)
        obs = self._observation(out.get(keys.slots), tokens)
        reward = out.get(keys.reward).to(torch.float32)
        return TensorDict({**obs, "reward": reward, **self._done(lead)}, batch_size=lead, device=self.device)
