"""The COMPAS world model as a TorchRL ``WorldModelWrapper``, and its factory."""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import unravel_key
from torchrl.data import TensorSpec
from torchrl.modules import WorldModel, WorldModelWrapper

from torchrl_compas._checks import get_key
from torchrl_compas.config import COMPASConfig
from torchrl_compas.io.saved import action_spec_of, check_description, keys_of, load_saved
from torchrl_compas.keys import COMPASKeys, next_key
from torchrl_compas.models import DVAE, ActionSlotTransformer, SlotDynamics, SlotEncoder, SlotRewardHead
from torchrl_compas.modules.slot_encoder import SlotEncoderModule, fixed_slot_init
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.tokenizer import TokenizerModule
from torchrl_compas.modules.torchrl_world_model import EncodeModule, as_torchrl_world_model
from torchrl_compas.modules.transformer import ActionSlotTransformerModule
from torchrl_compas.modules.transition import COMPASTransition
from torchrl_compas.protocol import action_size_from_spec, roll_out, step_through


class COMPASWorldModel(WorldModelWrapper):
    """COMPAS as a TorchRL world model: ``transition`` (slots, action) -> next (tokens, slots),
    then ``reward`` next slots -> ``("next", "reward") [*, 1]``.

    Built by :func:`make_compas_world_model`, once per dynamics: the transition it steps with is
    fixed at construction (:meth:`with_dynamics` builds a sibling that shares every component).
    Calling it on a tensordict with ``slots [*, K, D]`` and ``action [*, A]`` writes
    ``("next", "tokens") [*, N]`` (token dynamics), ``("next", "slots") [*, K, D]`` and
    ``("next", "reward") [*, 1]`` (default keys; see :attr:`keys`). It implements
    :class:`~torchrl_compas.protocol.SlotWorldModel`.

    Components (all reachable from this object):

    - :attr:`tokenizer`: the dVAE :class:`TokenizerModule` (pixels -> tokens; ``.decode``),
    - :attr:`slot_encoder`: the slot encoder (tokens -> slots, slot_attention),
    - :attr:`transformer`: the :class:`ActionSlotTransformerModule`,
    - :attr:`transition` / :attr:`reward_model`: the two operators of ``WorldModelWrapper``
      (also ``get_transition_model_operator()`` and ``get_reward_operator()``); the transition
      is :attr:`token_transition` (the paper's) unless the config or the factory chose another,
      e.g. the slot-space head :attr:`slot_dynamics` (``COMPASConfig.dynamics.kind="slots"``),
    - :attr:`token_transition`: the :class:`COMPASTransition` (generate tokens, re-encode),
    - :attr:`slot_dynamics`: the :class:`SlotSpaceTransition` head, or None.

    Use :meth:`encode` to turn frames into (tokens, slots) and :meth:`rollout` to predict ``k`` steps
    from ``k`` actions; :meth:`decode` maps predicted tokens back to frames.
    """

    has_decoder = True
    has_slot_masks = True

    def __init__(
        self,
        tokenizer: TokenizerModule,
        slot_encoder: TensorDictModuleBase,
        transition: TensorDictModuleBase,
        reward_model: TensorDictModuleBase,
        *,
        token_transition: COMPASTransition | None = None,
        slot_dynamics: SlotSpaceTransition | None = None,
        config: COMPASConfig,
        keys: COMPASKeys,
        action_size: int,
        discrete: bool,
    ) -> None:
        super().__init__(transition, reward_model)
        if token_transition is None:
            if not isinstance(transition, COMPASTransition):
                raise ValueError("token_transition is required when the transition is not a COMPASTransition.")
            token_transition = transition
        # registered only when not module[0], so that the state dict names each module once
        if token_transition is not transition:
            self._token_transition = token_transition
        if slot_dynamics is not None and slot_dynamics is not transition:
            self._slot_dynamics = slot_dynamics
        self._token_transition_ref = [token_transition]  # plain list: not a second registration
        self._slot_dynamics_ref = [slot_dynamics]
        self.tokenizer = tokenizer
        self.slot_encoder = slot_encoder
        self.config = config
        self.keys = keys
        self.action_size = action_size
        self.discrete = discrete

    kind = "compas"
    """The model kind a saved description names (``description["model"]``)."""

    @classmethod
    def from_description(cls, description: dict[str, Any], *, source: str = "the description") -> COMPASWorldModel:
        """The untrained model a saved description names (``config.json`` of an export, or a
        checkpoint's ``world_model``; :mod:`torchrl_compas.io.saved`); ``source`` names it in errors."""
        check_description(description, cls.kind, source=source)
        config = COMPASConfig.from_dict(description["model_config"])
        return make_compas_world_model(config, action_spec_of(description), keys=keys_of(description))

    @classmethod
    def from_pretrained(cls, path, device: str | torch.device = "cpu") -> COMPASWorldModel:
        """The trained model in an exported folder (``recipes/export.py``: ``model.safetensors`` +
        ``config.json``, no pickle, no dataset) or a run folder of ``recipes/train.py``, in eval
        mode (:func:`~torchrl_compas.io.saved.load_saved`)."""
        return load_saved(path, lambda d: cls.from_description(d, source=repr(str(path))), device=device)

    def observe_appearance(self, pixels: torch.Tensor, tokens: torch.Tensor) -> None:
        """Update the slot encoder's appearance keys from frames ``[*, 3, H, W]`` (float in
        ``[0, 1]``) and their tokens ``[*, N]`` (when its config has ``appearance_keys``; else
        nothing). ``COMPASLoss`` calls it at every training step."""
        encoder = getattr(self.slot_encoder, "encoder", None)
        if not (isinstance(encoder, SlotEncoder) and encoder.cfg.appearance_keys):
            return
        g = self.config.tokenizer.grid_size
        x = pixels.reshape(-1, *pixels.shape[-3:])
        c, p = x.shape[1], x.shape[-1] // g
        patches = x.unfold(2, p, p).unfold(3, p, p).permute(0, 2, 3, 1, 4, 5).reshape(x.shape[0], g * g, c * p * p)
        encoder.observe(tokens.reshape(-1, g * g), patches)

    @property
    def transition(self) -> TensorDictModuleBase:
        """The transition the world model steps with (``(slots, action) -> ("next", slots)``)."""
        return self.module[0]

    @property
    def token_transition(self) -> COMPASTransition:
        """The paper's transition: generate the next tokens with the cache, re-encode them."""
        return self._token_transition_ref[0]

    @property
    def slot_dynamics(self) -> SlotSpaceTransition | None:
        """The slot-space dynamics head, when the model has one."""
        return self._slot_dynamics_ref[0]

    @property
    def reward_model(self) -> TensorDictModuleBase:
        return self.module[1]

    @property
    def predicts_tokens(self) -> bool:
        """Whether a step writes the next frame's tokens (read from the transition's keys)."""
        return next_key(self.keys.tokens) in self.transition.out_keys

    @property
    def dynamics(self) -> str:
        """``"tokens"`` when a step predicts tokens, else ``"slots"``."""
        return "tokens" if self.predicts_tokens else "slots"

    def with_dynamics(self, kind: str) -> COMPASWorldModel:
        """The world model that steps with the token transition (``"tokens"``) or the slot-space
        head (``"slots"``): ``self`` when it already does, else a new world model built around the
        same components (parameters are shared, not copied; ``self`` is unchanged)."""
        if kind not in ("tokens", "slots"):
            raise ValueError(f"kind must be 'tokens' or 'slots'; got {kind!r}.")
        tok, head = self.token_transition, self.slot_dynamics
        if kind == "slots" and head is None:
            raise ValueError(
                "This world model has no slot-space dynamics head; build it with "
                "COMPASConfig.dynamics.kind='slots' (model.dynamics=slots in recipes/train.py)."
            )
        new = tok if kind == "tokens" else head
        if new is self.transition:
            return self
        sibling = COMPASWorldModel(
            self.tokenizer,
            self.slot_encoder,
            new,
            self.reward_model,
            token_transition=tok,
            slot_dynamics=head,
            config=self.config,
            keys=self.keys,
            action_size=self.action_size,
            discrete=self.discrete,
        )
        return sibling.train(self.training)

    @property
    def transformer(self) -> ActionSlotTransformerModule:
        return self.token_transition.transformer

    def compile_networks(self, **kwargs) -> None:
        """``torch.compile`` the dVAE, the token transformer and the slot-space head (in place;
        ``kwargs`` go to ``nn.Module.compile``)."""
        self.tokenizer.dvae.compile(**kwargs)
        self.transformer.transformer.compile(**kwargs)
        if self.slot_dynamics is not None:
            self.slot_dynamics.dynamics.compile(**kwargs)

    # ------------------------------------------------------------------------------ encoding
    def encode(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``tokens [*, N]``, ``slots [*, K, D]`` and ``slot_attention [*, K, N]`` from
        ``pixels [*, 3, H, W]`` (in place; returns ``tensordict``)."""
        pixels = get_key(tensordict, self.keys.pixels, "frames [*, 3, H, W]")
        tensordict.set(self.keys.tokens, self.tokenizer.encode(pixels))
        return self.slot_encoder(tensordict)

    def as_torchrl(self, *, decoder: bool = True) -> WorldModel:
        """This model through TorchRL's own world-model API: a ``torchrl.modules.WorldModel``
        whose ``encode`` writes ``tokens``, ``slots`` and ``slot_attention`` from ``pixels`` (this
        model's :meth:`encode`), whose ``step`` is this model's transition and reward head
        (``("next", "tokens")``, ``("next", "slots")``, ``("next", "reward")``) and whose
        ``decode`` writes the frames of ``tokens`` at ``keys.reconstruction``. Every module is this
        model's own: training one trains the other. Roll it out and plan on it with
        :class:`~torchrl_compas.envs.TorchRLWorldModelEnv` (TorchRL's ``WorldModelEnv``, fixed
        for our specs) and TorchRL's planners; ``decoder=False`` for planning (TorchRL decodes
        the current tokens at every step).

        Examples:
            >>> from tensordict import TensorDict
            >>> from torchrl.data import OneHot
            >>> from torchrl_compas import COMPASConfig, make_compas_world_model
            >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6)).eval()
            >>> tw = wm.as_torchrl()
            >>> td = tw.encode(TensorDict(pixels=torch.zeros(2, 3, 16, 16, dtype=torch.uint8), batch_size=[2]))
            >>> td["slots"].shape, tw.decode(td)["reconstruction"].shape
            (torch.Size([2, 3, 16]), torch.Size([2, 3, 16, 16]))
        """
        keys = self.keys
        encoded = [keys.tokens, *self.slot_encoder.out_keys]
        return as_torchrl_world_model(self, EncodeModule(self, encoded), decoder=decoder)

    def encode_pixels(
        self, pixels: torch.Tensor, generator: torch.Generator | int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``pixels [*, 3, H, W]`` -> ``(tokens int64 [*, N], slots [*, K, D])``.

        ``generator`` (a generator or an int seed) makes the slot initialisation reproducible
        (only for the default slot encoder; others use their own randomness).
        """
        tokens = self.tokenizer.encode(pixels)
        if isinstance(self.slot_encoder, SlotEncoderModule):
            return tokens, self.slot_encoder.encode(tokens, generator=generator)[0]
        return tokens, self.token_transition.encode_tokens(tokens)

    def fixed_slot_init(self, seed: int) -> AbstractContextManager[None]:
        """Within the block, every encoding starts from one slot initialisation drawn from
        ``seed`` (the default slot encoder; a custom one keeps its own randomness)."""
        return fixed_slot_init(self.slot_encoder, seed)

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """``tokens [*, N]`` -> frames ``[*, 3, H, W]`` in ``[0, 1]``."""
        return self.tokenizer.decode(tokens)

    @torch.no_grad()
    def render_slots(self, slots: torch.Tensor) -> torch.Tensor:
        """``slots [*, K, D]`` -> the frame they describe, ``[*, 3, H, W]`` in ``[0, 1]``: the
        decoder generates the current frame's tokens from them (the no-op branch of L_t) and the
        dVAE decodes those. Shows what imagined slots hold, the slot-space head's included."""
        return self.decode(self.transformer.generate(slots, None))

    # ------------------------------------------------------------------------------- rollout
    def step(self, slots: torch.Tensor, action: torch.Tensor) -> TensorDictBase:
        """One transition: ``slots [*, K, D]`` and ``action [*, A]`` -> the ``("next", ...)``
        tensordict ``[*]``: ``slots``, ``reward`` and, with token dynamics, ``tokens``."""
        return step_through(self, slots, action)

    @torch.no_grad()
    def rollout(self, tensordict: TensorDictBase, actions: torch.Tensor, *, decode: bool = False) -> TensorDictBase:
        """Predict ``k`` steps ahead from the current frame and ``k`` actions.

        Args:
            tensordict: batch ``[*]`` holding ``slots [*, K, D]``, or ``pixels [*, 3, H, W]``
                (then encoded first).
            actions: ``[*, k, A]``: ``actions[..., j, :]`` is applied at step j.
            decode: also decode every predicted frame into ``pixels [*, k, 3, H, W]``.

        Returns:
            a tensordict ``[*, k]`` with the predicted ``tokens``, ``slots`` and ``reward`` of
            frames t+1 .. t+k (and ``pixels`` when ``decode``).
        """
        if decode and not self.predicts_tokens:
            raise ValueError(
                "decode=True needs predicted tokens, but this world model steps in slot space "
                "(dynamics.kind='slots'); roll out world_model.with_dynamics('tokens'), or decode=False."
            )
        keys = self.keys

        def decode_step(out: TensorDictBase) -> None:
            out.set(keys.pixels, self.decode(out.get(keys.tokens)))

        return roll_out(self, tensordict, actions, on_step=decode_step if decode else None)


def make_compas_world_model(
    cfg: COMPASConfig,
    action_spec: TensorSpec | int,
    *,
    keys: COMPASKeys | None = None,
    slot_encoder: TensorDictModuleBase | None = None,
    reward_model: TensorDictModuleBase | None = None,
    transition: TensorDictModuleBase | None = None,
) -> COMPASWorldModel:
    """Build the COMPAS world model for an action spec.

    Args:
        cfg: model configuration (e.g. :meth:`COMPASConfig.paper_pong`).
        action_spec: the env's action spec: ``OneHot(n)`` for discrete actions, ``Bounded`` /
            ``Unbounded`` ``[A]`` for continuous ones (an int ``A`` is taken as continuous).
        keys: the keys of every component (default: :class:`~torchrl_compas.keys.COMPASKeys`'s).
        slot_encoder: replaces the default slot encoder; any TensorDict module that reads
            ``keys.tokens`` and writes ``keys.slots`` (``[*, K, D]`` with ``D = cfg.slots.slot_dim``).
        reward_model: replaces the default reward head; it must read ``("next", keys.slots)`` and
            write ``("next", keys.reward)``.
        transition: replaces the transition the world model steps with (default: the token
            transition, or the slot-space head when ``cfg.dynamics.kind == "slots"``); it must
            read ``keys.slots`` and ``keys.action`` and write ``("next", keys.slots)`` (and
            ``("next", keys.tokens)`` when it predicts tokens: the world model reads its
            capabilities from these keys).

    Returns:
        a :class:`COMPASWorldModel` (a ``torchrl.modules.WorldModelWrapper``).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
        >>> td = TensorDict(pixels=torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8), batch_size=[2])
        >>> wm.rollout(td, torch.eye(6)[:3].expand(2, 3, 6)).batch_size   # 3 steps ahead
        torch.Size([2, 3])
    """
    if not isinstance(cfg, COMPASConfig):
        raise ValueError(f"cfg must be a COMPASConfig (e.g. COMPASConfig.paper_pong()); got {type(cfg).__name__}.")
    action_size, discrete = action_size_from_spec(action_spec)
    if keys is None:
        keys = COMPASKeys()
    elif not isinstance(keys, COMPASKeys):
        raise ValueError(f"keys must be a COMPASKeys (torchrl_compas.keys); got {type(keys).__name__}.")
    pixels_key, action_key, tokens_key, slots_key = keys.pixels, keys.action, keys.tokens, keys.slots
    t = cfg.tokenizer
    tokenizer = TokenizerModule(
        DVAE(t), pixels_key=pixels_key, tokens_key=tokens_key, reconstruction_key=keys.reconstruction
    )
    if slot_encoder is None:
        slot_encoder = SlotEncoderModule(
            SlotEncoder(
                cfg.slots, t.vocab_size, t.num_tokens, patch_dim=t.channels * (t.image_size // t.grid_size) ** 2
            ),
            tokens_key=tokens_key,
            slots_key=slots_key,
            attention_key=keys.slot_attention,
        )
    else:
        _check_keys(slot_encoder, "slot_encoder", [tokens_key], [slots_key])
    transformer = ActionSlotTransformerModule(
        ActionSlotTransformer(cfg.transformer, t.vocab_size, t.num_tokens, cfg.slots.slot_dim, action_size),
        slots_key=slots_key,
        action_key=action_key,
        tokens_key=tokens_key,
        logits_key=keys.token_logits,
        one_hot_actions=discrete,
    )
    token_transition = COMPASTransition(
        transformer, slot_encoder, slots_key=slots_key, action_key=action_key, tokens_key=tokens_key
    )
    slot_dynamics = None
    if cfg.dynamics.kind == "slots":
        slot_dynamics = SlotSpaceTransition(
            SlotDynamics(cfg.dynamics, cfg.slots.slot_dim, action_size), slots_key=slots_key, action_key=action_key
        )
    if transition is None:
        transition = slot_dynamics if slot_dynamics is not None else token_transition
    else:
        _check_keys(transition, "transition", [slots_key, action_key], [next_key(slots_key)])
    if reward_model is None:
        reward_model = TensorDictModule(
            SlotRewardHead(cfg.slots.slot_dim, cfg.reward.hidden),
            in_keys=[next_key(slots_key)],
            out_keys=[next_key(keys.reward)],
        )
    else:
        _check_keys(reward_model, "reward_model", [next_key(slots_key)], [next_key(keys.reward)])
    return COMPASWorldModel(
        tokenizer,
        slot_encoder,
        transition,
        reward_model,
        token_transition=token_transition,
        slot_dynamics=slot_dynamics,
        config=cfg,
        keys=keys,
        action_size=action_size,
        discrete=discrete,
    )


def _check_keys(module, name: str, in_keys: list, out_keys: list) -> None:
    if not TensorDictModuleBase.is_tdmodule_compatible(module):
        raise ValueError(f"{name} must be a TensorDict module with in_keys/out_keys; got {type(module).__name__}.")
    missing_in = [k for k in in_keys if unravel_key(k) not in module.in_keys]
    missing_out = [k for k in out_keys if unravel_key(k) not in module.out_keys]
    if missing_in or missing_out:
        raise ValueError(
            f"{name} must read {in_keys} and write {out_keys}; it reads {module.in_keys} and writes "
            f"{module.out_keys}. Build it with those keys, or pass the matching keys=COMPASKeys(...) to "
            f"make_compas_world_model."
        )
