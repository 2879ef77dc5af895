"""The COMPAS world model as a TorchRL ``WorldModelWrapper``, and its factory."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Categorical, OneHot, TensorSpec
from torchrl.modules import WorldModelWrapper

from torchrl_compas import keys as K
from torchrl_compas._checks import get_key
from torchrl_compas.config import COMPASConfig
from torchrl_compas.models import DVAE, ActionSlotTransformer, SlotDynamics, SlotEncoder, SlotRewardHead
from torchrl_compas.modules.slot_encoder import SlotEncoderModule
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.tokenizer import TokenizerModule
from torchrl_compas.modules.transformer import ActionSlotTransformerModule
from torchrl_compas.modules.transition import COMPASTransition, next_key


@dataclass
class COMPASKeys:
    """The keys one COMPAS world model reads and writes (``("next", key)`` for the next frame)."""

    pixels: NestedKey = K.PIXELS
    action: NestedKey = K.ACTION
    tokens: NestedKey = K.TOKENS
    slots: NestedKey = K.SLOTS
    slot_attention: NestedKey = K.SLOT_ATTENTION
    reconstruction: NestedKey = K.RECONSTRUCTION
    token_logits: NestedKey = K.TOKEN_LOGITS
    reward: NestedKey = K.REWARD


def action_size_from_spec(action_spec: TensorSpec | int) -> tuple[int, bool]:
    """``(A, discrete)`` for a one-hot or continuous action spec (or a plain size, continuous)."""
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


class COMPASWorldModel(WorldModelWrapper):
    """COMPAS as a TorchRL world model: ``transition`` (slots, action) -> next (tokens, slots),
    then ``reward`` next slots -> ``("next", "reward") [*, 1]``.

    Built by :func:`make_compas_world_model`. Calling it on a tensordict with ``slots [*, K, D]``
    and ``action [*, A]`` writes ``("next", "tokens") [*, N]``, ``("next", "slots") [*, K, D]`` and
    ``("next", "reward") [*, 1]`` (default keys; see :attr:`compas_keys`).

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
        elif token_transition is not transition:
            self._token_transition = token_transition  # registered only when it is not module[0]
        if slot_dynamics is not None and slot_dynamics is not transition:
            self._slot_dynamics = slot_dynamics
        self.tokenizer = tokenizer
        self.slot_encoder = slot_encoder
        self.config = config
        self.compas_keys = keys
        self.action_size = action_size
        self.discrete = discrete

    @property
    def transition(self) -> TensorDictModuleBase:
        """The transition the world model steps with (``(slots, action) -> ("next", slots)``)."""
        return self.module[0]

    @property
    def token_transition(self) -> COMPASTransition:
        """The paper's transition: generate the next tokens with the cache, re-encode them."""
        return self.module[0] if isinstance(self.module[0], COMPASTransition) else self._token_transition

    @property
    def slot_dynamics(self) -> SlotSpaceTransition | None:
        """The slot-space dynamics head, when the model has one."""
        if isinstance(self.module[0], SlotSpaceTransition):
            return self.module[0]
        return getattr(self, "_slot_dynamics", None)

    @property
    def reward_model(self) -> TensorDictModuleBase:
        return self.module[1]

    def set_dynamics(self, kind: str) -> COMPASWorldModel:
        """Step with the token transition (``"tokens"``) or the slot-space head (``"slots"``,
        when the model has one); both stay reachable. Returns ``self``."""
        if kind not in ("tokens", "slots"):
            raise ValueError(f"kind must be 'tokens' or 'slots'; got {kind!r}.")
        tok, head = self.token_transition, self.slot_dynamics
        if kind == "slots" and head is None:
            raise ValueError(
                "This world model has no slot-space dynamics head; build it with "
                "COMPASConfig.dynamics.kind='slots' (model.dynamics=slots in recipes/train.py)."
            )
        new = tok if kind == "tokens" else head
        if new is self.module[0]:
            return self
        for name in ("_token_transition", "_slot_dynamics"):
            self._modules.pop(name, None)
        self.module[0] = new
        if tok is not new:
            self._token_transition = tok
        if head is not None and head is not new:
            self._slot_dynamics = head
        return self

    @property
    def transformer(self) -> ActionSlotTransformerModule:
        return self.token_transition.transformer

    # ------------------------------------------------------------------------------ encoding
    def encode(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``tokens [*, N]``, ``slots [*, K, D]`` and ``slot_attention [*, K, N]`` from
        ``pixels [*, 3, H, W]`` (in place; returns ``tensordict``)."""
        pixels = get_key(tensordict, self.compas_keys.pixels, "frames [*, 3, H, W]")
        tensordict.set(self.compas_keys.tokens, self.tokenizer.encode(pixels))
        return self.slot_encoder(tensordict)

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

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """``tokens [*, N]`` -> frames ``[*, 3, H, W]`` in ``[0, 1]``."""
        return self.tokenizer.decode(tokens)

    # ------------------------------------------------------------------------------- rollout
    @torch.no_grad()
    def rollout(
        self, tensordict: TensorDictBase, actions: torch.Tensor, *, decode: bool = False
    ) -> TensorDictBase:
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
        keys = self.compas_keys

        def decode_step(out: TensorDictBase) -> None:
            tokens = out.get(keys.tokens, None)
            if tokens is None:
                raise ValueError(
                    "decode=True needs predicted tokens, but this world model steps in slot space "
                    "(dynamics.kind='slots'); roll out with world_model.token_transition, or decode=False."
                )
            out.set(keys.pixels, self.decode(tokens))

        return roll_out(self, tensordict, actions, on_step=decode_step if decode else None)


def roll_out(world_model, tensordict: TensorDictBase, actions: torch.Tensor, *, on_step=None) -> TensorDictBase:
    """The k-step loop behind every world model's ``rollout``: encode ``pixels`` when the
    tensordict has no ``slots``, then apply ``actions[..., j, :]`` at step j through the world
    model (``on_step(out)`` may add to each step's output). Returns the stacked ``("next", ...)``
    outputs ``[*, k]``."""
    keys = world_model.compas_keys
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
        td = TensorDict({keys.slots: slots, keys.action: actions.select(len(lead), j)}, batch_size=lead)
        out = world_model(td).get(K.NEXT)
        if on_step is not None:
            on_step(out)
        steps.append(out)
        slots = out.get(keys.slots)
    return torch.stack(steps, dim=len(lead))


def make_compas_world_model(
    cfg: COMPASConfig,
    action_spec: TensorSpec | int,
    *,
    pixels_key: NestedKey = K.PIXELS,
    action_key: NestedKey = K.ACTION,
    tokens_key: NestedKey = K.TOKENS,
    slots_key: NestedKey = K.SLOTS,
    slot_attention_key: NestedKey = K.SLOT_ATTENTION,
    reconstruction_key: NestedKey = K.RECONSTRUCTION,
    token_logits_key: NestedKey = K.TOKEN_LOGITS,
    reward_key: NestedKey = K.REWARD,
    slot_encoder: TensorDictModuleBase | None = None,
    reward_model: TensorDictModuleBase | None = None,
    transition: TensorDictModuleBase | None = None,
) -> COMPASWorldModel:
    """Build the COMPAS world model for an action spec.

    Args:
        cfg: model configuration (e.g. :meth:`COMPASConfig.paper_pong`).
        action_spec: the env's action spec: ``OneHot(n)`` for discrete actions, ``Bounded`` /
            ``Unbounded`` ``[A]`` for continuous ones (an int ``A`` is taken as continuous).
        pixels_key, action_key, tokens_key, slots_key, slot_attention_key, reconstruction_key,
            token_logits_key, reward_key: the keys of every component.
        slot_encoder: replaces the default slot encoder; any TensorDict module that reads
            ``tokens_key`` and writes ``slots_key`` (``[*, K, D]`` with ``D = cfg.slots.slot_dim``).
        reward_model: replaces the default reward head; it must read ``("next", slots_key)`` and
            write ``("next", reward_key)``.
        transition: replaces the transition the world model steps with (default: the token
            transition, or the slot-space head when ``cfg.dynamics.kind == "slots"``); it must
            read ``slots_key`` and ``action_key`` and write ``("next", slots_key)``.

    Returns:
        a :class:`COMPASWorldModel` (a ``torchrl.modules.WorldModelWrapper``).

    Examples:
        >>> from torchrl.data import OneHot
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
        >>> td = TensorDict(pixels=torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8), batch_size=[2])
        >>> wm.rollout(td, torch.eye(6)[:3].expand(2, 3, 6)).batch_size   # 3 steps ahead
        torch.Size([2, 3])
    """
    if not isinstance(cfg, COMPASConfig):
        raise ValueError(f"cfg must be a COMPASConfig (e.g. COMPASConfig.paper_pong()); got {type(cfg).__name__}.")
    action_size, discrete = action_size_from_spec(action_spec)
    keys = COMPASKeys(
        pixels=pixels_key,
        action=action_key,
        tokens=tokens_key,
        slots=slots_key,
        slot_attention=slot_attention_key,
        reconstruction=reconstruction_key,
        token_logits=token_logits_key,
        reward=reward_key,
    )
    t = cfg.tokenizer
    tokenizer = TokenizerModule(
        DVAE(t), pixels_key=pixels_key, tokens_key=tokens_key, reconstruction_key=reconstruction_key
    )
    if slot_encoder is None:
        slot_encoder = SlotEncoderModule(
            SlotEncoder(cfg.slots, t.vocab_size, t.num_tokens),
            tokens_key=tokens_key,
            slots_key=slots_key,
            attention_key=slot_attention_key,
        )
    else:
        _check_keys(slot_encoder, "slot_encoder", [tokens_key], [slots_key])
    transformer = ActionSlotTransformerModule(
        ActionSlotTransformer(cfg.transformer, t.vocab_size, t.num_tokens, cfg.slots.slot_dim, action_size),
        slots_key=slots_key,
        action_key=action_key,
        tokens_key=tokens_key,
        logits_key=token_logits_key,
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
            out_keys=[next_key(reward_key)],
        )
    else:
        _check_keys(reward_model, "reward_model", [next_key(slots_key)], [next_key(reward_key)])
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
            f"{module.out_keys}. Build it with those keys, or pass the matching key arguments to "
            f"make_compas_world_model."
        )
