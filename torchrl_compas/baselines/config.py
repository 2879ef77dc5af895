"""Configuration of the C-SWM baselines (Kipf et al., 2020; action attention: Biza et al., 2022)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal, get_args

Encoder = Literal["small", "medium", "large"]
ActionAttention = Literal["none", "soft", "hard"]
ActionBinding = Literal["copy", "per_object"]
ENCODERS: tuple[str, ...] = get_args(Encoder)
ATTENTIONS: tuple[str, ...] = get_args(ActionAttention)
BINDINGS: tuple[str, ...] = get_args(ActionBinding)


@dataclass
class CSWMConfig:
    """One C-SWM model.

    Args:
        image_size: frame side (square frames).
        channels: frame channels.
        encoder: object extractor: ``"small"`` (one conv with kernel = stride = image_size / 5:
            one feature per cell of a 5x5 grid; C-SWM's 2D Shapes encoder, 10x10 at 50 px),
            ``"medium"`` (9x9 conv, then a 5x5 stride-5 conv; C-SWM's Atari encoder) or
            ``"large"`` (four 3x3 convs at full resolution; C-SWM's 3D encoder).
        num_objects: ``K``, feature maps = object embeddings.
        embedding_dim: ``D`` of one object embedding.
        hidden_dim: width of the object MLP and of the GNN (C-SWM: 512); the CNN uses
            ``hidden_dim // 16`` channels, as C-SWM.
        action_attention: ``"none"`` (C-SWM: the action is bound by ``action_binding``),
            ``"soft"`` or ``"hard"`` (Biza et al.: attention over objects binds it).
        action_binding: without attention, ``"copy"`` gives the whole action to every object
            (C-SWM's Atari setting, also used for continuous actions); ``"per_object"`` reads a
            one-hot of ``K * a`` entries as object x action (C-SWM's 2D Shapes setting).
        attention_dim: key/query width of the action attention.
        sigma: energy scale: ``E = 0.5 / sigma^2 * squared distance``.
        hinge: margin of the negative term.
    """

    image_size: int = 64
    channels: int = 3
    encoder: Encoder = "medium"
    num_objects: int = 5
    embedding_dim: int = 4
    hidden_dim: int = 512
    action_attention: ActionAttention = "none"
    action_binding: ActionBinding = "copy"
    attention_dim: int = 32
    sigma: float = 0.5
    hinge: float = 1.0

    def __post_init__(self) -> None:
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {ENCODERS}; got {self.encoder!r}.")
        if self.action_attention not in ATTENTIONS:
            raise ValueError(f"action_attention must be one of {ATTENTIONS}; got {self.action_attention!r}.")
        if self.action_binding not in BINDINGS:
            raise ValueError(f"action_binding must be one of {BINDINGS}; got {self.action_binding!r}.")
        for name in ("num_objects", "embedding_dim", "attention_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1; got {getattr(self, name)}.")
        if self.hidden_dim < 16:
            raise ValueError(
                f"hidden_dim must be >= 16 (the CNN has hidden_dim // 16 channels); got {self.hidden_dim}."
            )
        if self.encoder == "small" and self.image_size < 5:
            raise ValueError(f"the small encoder needs image_size >= 5 (a 5x5 grid); got {self.image_size}.")
        if self.encoder == "medium" and self.image_size < 5:
            raise ValueError(f"the medium encoder needs image_size >= 5; got {self.image_size}.")
        if not self.sigma > 0:
            raise ValueError(f"sigma must be > 0; got {self.sigma}.")

    @property
    def feature_size(self) -> int:
        """Side of one object's feature map."""
        if self.encoder == "small":
            return 5
        if self.encoder == "medium":
            return (self.image_size - 5) // 5 + 1
        return self.image_size

    # ------------------------------------------------------------------------------ presets
    @classmethod
    def shapes(cls, **overrides: Any) -> CSWMConfig:
        """C-SWM's 2D Shapes model: small encoder, 5 objects, 2-d embeddings, per-object actions."""
        base = dict(encoder="small", num_objects=5, embedding_dim=2, action_binding="per_object")
        return cls(**{**base, **overrides})

    @classmethod
    def pong(cls, **overrides: Any) -> CSWMConfig:
        """C-SWM's Atari model (Kipf et al.; Biza et al.'s Pong runs): medium encoder, 3 objects,
        4-d embeddings, the action copied to every object. C-SWM fed two stacked 50x50 frames;
        here one 64x64 frame, the COMPAS protocol."""
        base = dict(encoder="medium", num_objects=3, embedding_dim=4, action_binding="copy")
        return cls(**{**base, **overrides})

    @classmethod
    def trifinger(cls, **overrides: Any) -> CSWMConfig:
        """Our choice for TriFinger (the COMPAS paper used C-SWM's physics configuration): the
        medium encoder on 96x96 frames, 6 objects (COMPAS's slot count: 3 fingers, cube(s),
        goal, background), 4-d embeddings, the continuous action copied to every object."""
        base = dict(image_size=96, encoder="medium", num_objects=6, embedding_dim=4, action_binding="copy")
        return cls(**{**base, **overrides})

    @classmethod
    def tiny(cls, **overrides: Any) -> CSWMConfig:
        """A small model for tests: 20x20 frames, hidden width 64."""
        base = dict(
            image_size=20, encoder="small", num_objects=5, embedding_dim=2, hidden_dim=64, action_binding="per_object"
        )
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CSWMConfig:
        return cls(**d)
