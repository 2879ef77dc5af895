"""The C-SWM baselines as TorchRL components: TensorDict modules composed into a
``WorldModelWrapper``, with the same keys and the same ``encode`` / ``rollout`` interface as
:class:`~torchrl_compas.COMPASWorldModel`, so that one evaluation harness serves every model."""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec
from torchrl.modules import WorldModel, WorldModelWrapper

from torchrl_compas import keys as K
from torchrl_compas._checks import check_pixels, fold, get_key, unfold
from torchrl_compas.baselines.config import CSWMConfig
from torchrl_compas.baselines.encoder import ObjectEncoder
from torchrl_compas.baselines.transition import CSWMTransition
from torchrl_compas.io.saved import action_spec_of, check_description, keys_of, load_saved
from torchrl_compas.keys import COMPASKeys, next_key
from torchrl_compas.models import SlotRewardHead
from torchrl_compas.modules.slot_transition import SlotSpaceTransition
from torchrl_compas.modules.torchrl_world_model import as_torchrl_world_model
from torchrl_compas.protocol import action_size_from_spec, roll_out, step_through


class ObjectEncoderModule(TensorDictModuleBase):
    """Frames to object embeddings: reads ``pixels [*, C, H, W]`` (uint8 or float in [0, 1]),
    writes ``slots [*, K, D]`` and, when ``maps_key`` is set, the object feature maps
    ``[*, K, S * S]`` (C-SWM's counterpart of slot masks)."""

    def __init__(
        self,
        encoder: ObjectEncoder,
        *,
        pixels_key: NestedKey = K.PIXELS,
        slots_key: NestedKey = K.SLOTS,
        maps_key: NestedKey | None = K.SLOT_ATTENTION,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.pixels_key, self.slots_key, self.maps_key = pixels_key, slots_key, maps_key
        self.in_keys = [pixels_key]
        self.out_keys = [slots_key] + ([maps_key] if maps_key is not None else [])

    def encode(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``pixels [*, C, H, W]`` -> (embeddings ``[*, K, D]``, maps ``[*, K, S * S]``)."""
        cfg = self.encoder.cfg
        x, lead = fold(check_pixels(pixels, cfg.image_size, cfg.channels), 3)
        maps = self.encoder.feature_maps(x).flatten(2)  # [B, K, S * S]
        return unfold(self.encoder.mlp(maps), lead), unfold(maps, lead)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        z, maps = self.encode(get_key(tensordict, self.pixels_key, "frames [*, C, H, W]"))
        tensordict.set(self.slots_key, z)
        if self.maps_key is not None:
            tensordict.set(self.maps_key, maps)
        return tensordict


class CSWMWorldModel(WorldModelWrapper):
    """C-SWM (or an action-attention variant) as a TorchRL world model.

    Calling it on ``slots [*, K, D]`` and ``action [*, A]`` writes ``("next", "slots")`` and
    ``("next", "reward") [*, 1]`` (an untrained head, present for the ``WorldModelWrapper``
    interface; C-SWM learns no reward). Components: :attr:`encoder` (pixels -> object
    embeddings), :attr:`transition` (its network: :attr:`dynamics`), :attr:`reward_model`. Keys
    are in :attr:`keys` (``slots`` names the object embeddings). It implements
    :class:`~torchrl_compas.protocol.SlotWorldModel` without a decoder: pixel metrics do not apply.
    """

    has_decoder = False
    predicts_tokens = False

    def __init__(
        self,
        encoder: ObjectEncoderModule,
        transition: SlotSpaceTransition,
        reward_model: TensorDictModuleBase,
        *,
        config: CSWMConfig,
        keys: COMPASKeys,
        action_size: int,
        discrete: bool,
    ) -> None:
        super().__init__(transition, reward_model)
        self.encoder = encoder
        self.config = config
        self.keys = keys
        self.has_slot_masks = encoder.maps_key is not None
        self.action_size = action_size
        self.discrete = discrete

    kind = "cswm"
    """The model kind a saved description names (``description["model"]``)."""

    @classmethod
    def from_description(cls, description: dict[str, Any], *, source: str = "the description") -> CSWMWorldModel:
        """The untrained baseline a saved description names (``config.json`` of an export, or a
        checkpoint's ``world_model``; :mod:`torchrl_compas.io.saved`); ``source`` names it in errors."""
        check_description(description, cls.kind, source=source)
        config = CSWMConfig.from_dict(description["model_config"])
        maps = description.get("has_slot_masks", True)
        return make_cswm_world_model(config, action_spec_of(description), keys=keys_of(description), maps=maps)

    @classmethod
    def from_pretrained(cls, path, device: str | torch.device = "cpu") -> CSWMWorldModel:
        """The trained baseline in an exported folder or a run folder, in eval mode
        (:func:`~torchrl_compas.io.saved.load_saved`)."""
        return load_saved(path, lambda d: cls.from_description(d, source=repr(str(path))), device=device)

    @property
    def transition(self) -> SlotSpaceTransition:
        return self.module[0]

    @property
    def reward_model(self) -> TensorDictModuleBase:
        return self.module[1]

    @property
    def dynamics(self) -> CSWMTransition:
        """The transition network (its ``mode``: ``"none"``, ``"soft"`` or ``"hard"`` action attention)."""
        return self.transition.dynamics

    def compile_networks(self, **kwargs) -> None:
        """``torch.compile`` the object extractor and the transition network (in place)."""
        self.encoder.encoder.compile(**kwargs)
        self.dynamics.compile(**kwargs)

    def encode(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write ``slots [*, K, D]`` (and the feature maps) from ``pixels`` (in place)."""
        return self.encoder(tensordict)

    def as_torchrl(self, *, decoder: bool = False) -> WorldModel:
        """This model through TorchRL's own world-model API: a ``torchrl.modules.WorldModel``
        whose ``encode`` is this model's object encoder (``pixels`` -> ``slots``, feature maps)
        and whose ``step`` is its transition and reward head; C-SWM has no decoder. The modules
        are this model's own (see :meth:`torchrl_compas.COMPASWorldModel.as_torchrl`)."""
        return as_torchrl_world_model(self, self.encoder, decoder=decoder)

    def encode_pixels(self, pixels: torch.Tensor, generator=None) -> tuple[None, torch.Tensor]:
        """``pixels [*, C, H, W]`` -> ``(None, objects [*, K, D])`` (no tokens; deterministic)."""
        return None, self.encoder.encode(pixels)[0]

    def fixed_slot_init(self, seed: int) -> AbstractContextManager[None]:
        """A no-op: C-SWM's encoder is deterministic."""
        return nullcontext()

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        raise ValueError("C-SWM has no decoder (has_decoder is False): it predicts object embeddings, not frames.")

    def step(self, slots: torch.Tensor, action: torch.Tensor) -> TensorDictBase:
        """One transition: ``slots [*, K, D]``, ``action [*, A]`` -> ``("next", ...)`` ``[*]``
        with ``slots`` and ``reward``."""
        return step_through(self, slots, action)

    def rollout(self, tensordict: TensorDictBase, actions: torch.Tensor) -> TensorDictBase:
        """Predict ``k`` steps from ``slots [*, K, D]`` (or ``pixels``, encoded first) and
        ``actions [*, k, A]``; returns a tensordict ``[*, k]`` with ``slots`` and ``reward``."""
        return roll_out(self, tensordict, actions)


def make_cswm_world_model(
    cfg: CSWMConfig,
    action_spec: TensorSpec | int,
    *,
    keys: COMPASKeys | None = None,
    maps: bool = True,
) -> CSWMWorldModel:
    """Build C-SWM (``cfg.action_attention="none"``) or its soft / hard action-attention variant.

    Args:
        cfg: e.g. :meth:`CSWMConfig.shapes`, :meth:`CSWMConfig.pong`, :meth:`CSWMConfig.trifinger`.
        action_spec: ``OneHot(n)`` (discrete) or ``Bounded`` / ``Unbounded [A]`` (continuous).
        keys: the keys (``pixels``, ``action``, ``slots`` for the object embeddings,
            ``slot_attention`` for the object feature maps, ``reward``); default
            :class:`~torchrl_compas.keys.COMPASKeys`'s.
        maps: also write the object feature maps at ``keys.slot_attention`` in :meth:`encode`.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> wm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
        >>> td = TensorDict(pixels=torch.randint(0, 256, (2, 3, 20, 20), dtype=torch.uint8), batch_size=[2])
        >>> wm.rollout(td, torch.eye(20)[:3].expand(2, 3, 20))["slots"].shape   # 3 steps ahead
        torch.Size([2, 3, 5, 2])
    """
    if not isinstance(cfg, CSWMConfig):
        raise ValueError(f"cfg must be a CSWMConfig (e.g. CSWMConfig.pong()); got {type(cfg).__name__}.")
    action_size, discrete = action_size_from_spec(action_spec)
    if keys is None:
        keys = COMPASKeys()
    elif not isinstance(keys, COMPASKeys):
        raise ValueError(f"keys must be a COMPASKeys (torchrl_compas.keys); got {type(keys).__name__}.")
    maps_key = keys.slot_attention if maps else None
    encoder = ObjectEncoderModule(ObjectEncoder(cfg), pixels_key=keys.pixels, slots_key=keys.slots, maps_key=maps_key)
    transition = SlotSpaceTransition(CSWMTransition(cfg, action_size), slots_key=keys.slots, action_key=keys.action)
    reward = TensorDictModule(
        SlotRewardHead(cfg.embedding_dim, 64), in_keys=[next_key(keys.slots)], out_keys=[next_key(keys.reward)]
    )
    return CSWMWorldModel(
        encoder, transition, reward, config=cfg, keys=keys, action_size=action_size, discrete=discrete
    )
