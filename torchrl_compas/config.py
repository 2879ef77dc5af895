"""Configuration dataclasses for COMPAS.

One dataclass per component, and :class:`COMPASConfig` on top with the presets
:meth:`COMPASConfig.paper_pong`, :meth:`COMPASConfig.paper_trifinger` and :meth:`COMPASConfig.tiny`.
Every dataclass checks itself in ``__post_init__``: an invalid combination raises ``ValueError`` at
construction, not ten minutes into training.

The paper presets follow Tables 5-7 of Kirilenko et al. (COMPAS). The paper does not give the
number of slots; our choice per preset is documented on the constructors.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal, get_args

SlotInit = Literal["gaussian", "learned", "farthest"]
"""How slot attention starts: the paper's learned Gaussian, K learned slots, or K tokens far apart
(farthest-point seeds, then soft k-means on the keys)."""
DynamicsKind = Literal["tokens", "slots"]
"""What the world model steps in: token space (the paper) or slot space (our head)."""
SLOT_INITS: tuple[str, ...] = get_args(SlotInit)
DYNAMICS_KINDS: tuple[str, ...] = get_args(DynamicsKind)
APPEARANCE_SCALE = 10.0
"""Pixel values to appearance keys (``SlotEncoderConfig.appearance_keys``). With the farthest
init's logit ``-|k - c|^2 / 2 * D^-0.5`` (``D = 64``), a token one full-contrast pixel away from a
slot's centroid (three channels at 1) scores 19 lower: a small object's token (Pong's ball, a
few pixels in a background patch) still leaves the background's slot."""
APPEARANCE_MOMENTUM = 0.1
"""Weight of a training batch in each token's running-mean patch (appearance keys)."""
HUE_WEIGHTS = (0.1, 2.0, 0.05)
"""``(a, b, c)`` of hue appearance keys (``SlotEncoderConfig.appearance_hue``): a pixel ``rgb``
with brightness ``l`` (the mean of its channels) has the colour ``h = (rgb - l) / (l + c)``, and
each pixel of a token's mean patch becomes ``a l + b h*``, ``h*`` the colour of the patch's most
colourful pixel. Greys of any shade fall together, an object's lit and shaded faces keep one
colour, and a cell that holds a few pixels of an object (its edge) takes the object's colour.
Picked on TriFinger Push 64 px (README, "Where we differ")."""


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive int; got {value!r}.")


@dataclass
class TokenizerConfig:
    """dVAE tokenizer (paper Tables 5 and 6).

    Attributes:
        image_size: side of the square input frame ``H = W``; must be divisible by 4 (the encoder's
            4x4 stride-4 convolution and the decoder's two PixelShuffle x2 stages).
        channels: image channels (3 for RGB).
        vocab_size: number of discrete tokens ``V``.
        hidden: width of the encoder and decoder convolutions.
        local_decoder: each token decodes to its own ``4 x 4`` patch (not in the paper: 1x1
            convolutions in place of Table 6's two 3x3 ones). A token must then say on its own
            what its patch shows, so two objects that look different get different tokens; with
            3x3 kernels the decoder tells them apart by their neighbours, and on Pong the ball
            and the agent's paddle shared one token (the slots, which see tokens, could not
            part them).

    The Gumbel-softmax temperature is not part of the model: it starts at 1 and follows the
    training schedule (``recipes/train.py``'s ``optim.tau_start/tau_end/tau_steps``,
    :func:`~torchrl_compas.training.schedules.cosine_tau`, applied with ``TokenizerModule.set_tau``).
    """

    image_size: int = 64
    channels: int = 3
    vocab_size: int = 512
    hidden: int = 64
    local_decoder: bool = False

    def __post_init__(self) -> None:
        _check_positive(self, "image_size", "channels", "vocab_size", "hidden")
        if self.image_size % 4 != 0:
            raise ValueError(
                f"TokenizerConfig.image_size must be divisible by 4 (the dVAE downsamples by 4); "
                f"got image_size={self.image_size}. Resize frames to e.g. "
                f"{max(4, self.image_size // 4 * 4)} or {self.image_size // 4 * 4 + 4}."
            )

    @property
    def grid_size(self) -> int:
        """Side of the token grid, ``image_size // 4``."""
        return self.image_size // 4

    @property
    def num_tokens(self) -> int:
        """Tokens per frame ``N = (H / 4) * (W / 4)``."""
        return self.grid_size**2


@dataclass
class SlotEncoderConfig:
    """Slot encoder: token embedding + positions, LayerNorm + MLP, slot attention.

    Attributes:
        num_slots: number of slots ``K``.
        slot_dim: slot width ``D`` (paper: 64).
        iterations: slot-attention iterations (paper: 5).
        embed_dim: width of the token embedding fed to slot attention.
        mlp_hidden: hidden width of the input MLP and of the slot update MLP.
        epsilon: added to the attention before the weighted mean over inputs.
        init: ``"gaussian"`` (the paper: slots drawn from a learned diagonal Gaussian),
            ``"learned"`` (K learned starting slots, no randomness, as BO-QSA) or ``"farthest"``
            (not in the paper: slots start at K tokens far apart in key space and take tokens by
            key distance, soft k-means; with ``fixed_keys`` every distinct token then has a slot of
            its own while there are at most K of them, and training cannot merge two).
        position_std: standard deviation of the learned position embedding at initialisation
            (the public code's 1.0, the scale of the token embedding). At 0.02 (the GPT-2
            init) the slot-attention inputs hardly depend on where a token is: on 2D Shapes the
            slots then carried no position and the decoder ignored them (slot-dependence gap
            0.00 vs 0.65 nats at step 500).
        key_position: weight of the position embedding in the inputs that slot attention's keys
            are computed from (the values always get it at weight 1). 1: one input for keys and
            values (the paper's). Below 1, which slot a token joins depends more on what the
            token is than on where it is, while each slot still learns where its tokens are.
        fixed_keys: slot attention's keys are a fixed random code of each token (and, with
            ``key_position > 0``, of each position at that weight), drawn at construction and
            never trained, instead of a learned projection of the embedded tokens. Which slot a
            token joins then depends on what the token is, and training cannot merge the keys of
            two kinds of token (learned keys merged two 2D Shapes objects with the background).
        appearance_keys: with ``fixed_keys`` and ``init="farthest"`` (not in the paper): a token's
            key is what it looks like in the data (the mean of the ``p x p`` pixel patches the dVAE
            gave that token in training, ``[C * p * p]`` values in ``[0, 1]`` times
            :data:`APPEARANCE_SCALE`, a running mean) instead of a random code, so that tokens
            that look alike have nearby keys and k-means groups the several tokens of one object
            (its inside and its edges) into one slot, where random codes give every token id a
            slot of its own. With ``key_position > 0`` the key also holds the token's grid
            coordinates in ``[0, 1]`` at that weight (same scale), which splits look-alike
            objects that lie apart. ``COMPASLoss`` updates the means at every training step
            (:meth:`~torchrl_compas.modules.world_model.COMPASWorldModel.observe_appearance`).
        appearance_hue: with ``appearance_keys`` (not in the paper): the key sees a token's mean
            patch by the hue of its most colourful pixel rather than by its brightness
            (:data:`HUE_WEIGHTS`), so that k-means parts coloured objects, edges included, from a
            background shaded in greys.
        attention_grad: the loss's gradient reaches slot attention's weights (the paper's). False:
            the weights are detached (which tokens a slot takes is left to the iterations, never
            pushed by the loss), the slots' content still trains.
        mixture_decoder: also build a :class:`~torchrl_compas.models.slot_decoder.SlotMixtureDecoder`
            (not in the paper): each slot predicts the tokens of its own frame on its own, mixed
            by the slot-attention masks; trained by ``COMPASLoss(slot_decoder_coef=...)``.
        mixture_positions: the mixture decoder reads the token positions (a spatial-broadcast
            decoder: one slot can describe several objects) or not (each slot predicts one
            distribution over the vocabulary for all its tokens: a slot pays for holding two
            kinds of token).
    """

    num_slots: int = 5
    slot_dim: int = 64
    iterations: int = 5
    embed_dim: int = 128
    mlp_hidden: int = 128
    epsilon: float = 1e-8
    init: SlotInit = "gaussian"
    position_std: float = 1.0
    key_position: float = 1.0
    fixed_keys: bool = False
    appearance_keys: bool = False
    appearance_hue: bool = False
    attention_grad: bool = True
    mixture_decoder: bool = False
    mixture_positions: bool = True

    def __post_init__(self) -> None:
        _check_positive(self, "num_slots", "slot_dim", "iterations", "embed_dim", "mlp_hidden")
        if not self.position_std >= 0:
            raise ValueError(f"SlotEncoderConfig.position_std must be >= 0; got {self.position_std}.")
        if not (0 <= self.key_position <= 1):
            raise ValueError(f"SlotEncoderConfig.key_position must be in [0, 1]; got {self.key_position}.")
        if not (self.epsilon > 0 and math.isfinite(self.epsilon)):
            raise ValueError(f"SlotEncoderConfig.epsilon must be a small positive number (1e-8); got {self.epsilon}.")
        if self.init not in SLOT_INITS:
            raise ValueError(f"SlotEncoderConfig.init must be one of {SLOT_INITS}; got {self.init!r}.")
        if self.appearance_keys and not (self.fixed_keys and self.init == "farthest"):
            raise ValueError(
                "SlotEncoderConfig.appearance_keys groups tokens by k-means on what they look like, which "
                f"needs fixed_keys=True and init='farthest'; got fixed_keys={self.fixed_keys}, init={self.init!r}."
            )
        if self.appearance_hue and not self.appearance_keys:
            raise ValueError(
                "SlotEncoderConfig.appearance_hue changes how appearance keys see colour; set appearance_keys=True "
                "(with fixed_keys=True and init='farthest') too, or appearance_hue=False."
            )


@dataclass
class TransformerConfig:
    """Action-slot transformer decoder (paper Table 7).

    Attributes:
        layers: number of pre-LN decoder blocks (paper: 6).
        heads: attention heads (paper: 4); must divide ``width``.
        width: model width (paper: 128).
        mlp_ratio: hidden width of each block's MLP as a multiple of ``width``.
        dropout: dropout on attention outputs and MLPs (0 in the paper presets).
        memory_norm: LayerNorm over the cross-attention memory (projected slots and action
            token). The paper does not say; without it the memory enters cross-attention at
            ~1/13 (slots) and ~1/150 (action) of the decoder stream's scale at initialisation,
            and the decoder learns from its causal prefix long before it reads the slots.
        input_mask: training only: each teacher-forced decoder input after BOS is replaced by
            BOS with this probability (0: the paper's plain teacher forcing), so that the
            decoder cannot predict a frame from its own prefix alone.
        parallel: predict all ``N`` tokens of a frame at once from the memory and their positions
            (every decoder input is BOS, self-attention sees all positions, one pass generates a
            frame) instead of one by one from the prefix (the paper's). Not in the paper: an
            autoregressive decoder trained by teacher forcing learns a frame from its own prefix
            and can regenerate it poorly from the slots alone; a parallel one must read them.
    """

    layers: int = 6
    heads: int = 4
    width: int = 128
    mlp_ratio: int = 4
    dropout: float = 0.0
    memory_norm: bool = True
    input_mask: float = 0.0
    parallel: bool = False

    def __post_init__(self) -> None:
        _check_positive(self, "layers", "heads", "width", "mlp_ratio")
        if self.width % self.heads != 0:
            raise ValueError(
                f"TransformerConfig.width must be divisible by heads; got width={self.width}, "
                f"heads={self.heads}. Pick e.g. width={self.width // self.heads * self.heads or self.heads}."
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"TransformerConfig.dropout must be in [0, 1); got {self.dropout}.")
        if not 0.0 <= self.input_mask <= 1.0:
            raise ValueError(f"TransformerConfig.input_mask must be in [0, 1]; got {self.input_mask}.")


@dataclass
class RewardHeadConfig:
    """Permutation-invariant reward head over slots (not in the paper; TorchRL needs one).

    Attributes:
        hidden: width of the attention pooling and of the MLP.
    """

    hidden: int = 128

    def __post_init__(self) -> None:
        _check_positive(self, "hidden")


@dataclass
class DynamicsConfig:
    """Which transition the world model steps with, and the slot-space head's size.

    Attributes:
        kind: ``"tokens"`` (the paper: generate the next frame's tokens autoregressively, then
            re-encode them into slots) or ``"slots"`` (a transformer over the slots plus an
            action token predicts the next slots directly: one pass instead of N decoder steps;
            trained by ``COMPASLoss``'s ``loss_slot_dynamics`` against the next frame's slots).
            The token transformer is built and trained either way.
        layers, heads, width: the slot-space transformer (``width`` divisible by ``heads``).
    """

    kind: DynamicsKind = "tokens"
    layers: int = 2
    heads: int = 4
    width: int = 128

    def __post_init__(self) -> None:
        if self.kind not in DYNAMICS_KINDS:
            raise ValueError(f"DynamicsConfig.kind must be one of {DYNAMICS_KINDS}; got {self.kind!r}.")
        _check_positive(self, "layers", "heads", "width")
        if self.width % self.heads != 0:
            raise ValueError(
                f"DynamicsConfig.width must be divisible by heads; got width={self.width}, heads={self.heads}."
            )


_LEGACY_TOKENIZER_FIELDS = ("tau_start", "tau_end", "tau_steps")


@dataclass
class COMPASConfig:
    """Full COMPAS configuration.

    Attributes:
        tokenizer: the dVAE.
        slots: the slot encoder.
        transformer: the action-slot transformer.
        reward: the reward head.
        dynamics: the transition used to step (token space, the paper's, or slot space).
        seed: default seed for scripts built on this config.

    Examples:
        >>> cfg = COMPASConfig.paper_pong()
        >>> cfg.tokenizer.num_tokens
        256
        >>> COMPASConfig.tiny().slots.num_slots
        3
    """

    tokenizer: TokenizerConfig = field(default_factory=TokenizerConfig)
    slots: SlotEncoderConfig = field(default_factory=SlotEncoderConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    reward: RewardHeadConfig = field(default_factory=RewardHeadConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        for f, cls in (
            ("tokenizer", TokenizerConfig),
            ("slots", SlotEncoderConfig),
            ("transformer", TransformerConfig),
            ("reward", RewardHeadConfig),
            ("dynamics", DynamicsConfig),
        ):
            value = getattr(self, f)
            if isinstance(value, dict):
                if cls is TokenizerConfig:  # configs saved before the schedule left the model
                    value = {k: v for k, v in value.items() if k not in _LEGACY_TOKENIZER_FIELDS}
                setattr(self, f, cls(**value))
            elif not isinstance(value, cls):
                raise ValueError(
                    f"COMPASConfig.{f} must be a {cls.__name__} or a dict of its fields; got {type(value).__name__}."
                )
        if self.slots.init == "farthest" and self.dynamics.kind == "slots":
            raise ValueError(
                "COMPASConfig: slots.init='farthest' encodes each frame from its own tokens, but "
                "dynamics.kind='slots' encodes frame t+1 from frame t's slots; use slots.init='gaussian' "
                "with dynamics 'slots', or dynamics.kind='tokens'."
            )

    @property
    def num_tokens(self) -> int:
        """Tokens per frame ``N``."""
        return self.tokenizer.num_tokens

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON/YAML friendly); ``COMPASConfig.from_dict`` inverts it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> COMPASConfig:
        """Build a config from :meth:`to_dict`'s output; unknown fields raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"Unknown COMPASConfig field(s) {sorted(unknown)}; expected a subset of {sorted(known)}.")
        return cls(**data)

    @classmethod
    def paper_pong(cls, num_slots: int = 5) -> COMPASConfig:
        """Paper preset for Atari Pong: 64x64 frames, 256 tokens, vocabulary 512.

        ``num_slots=5``: the cropped Pong frame (rows 35:190, no score) holds the two paddles, the
        ball and the background; one spare slot lets slot attention split the background without
        merging two objects.
        """
        return cls(
            tokenizer=TokenizerConfig(image_size=64),
            slots=SlotEncoderConfig(num_slots=num_slots),
        )

    @classmethod
    def paper_trifinger(cls, num_slots: int = 6) -> COMPASConfig:
        """Paper preset for TriFinger (CausalWorld) Push/Stack: 96x96 frames, 576 tokens.

        ``num_slots=6``: three fingertips, up to two cubes (Stack) and the arena; Push leaves one
        spare slot for the background.
        """
        return cls(
            tokenizer=TokenizerConfig(image_size=96),
            slots=SlotEncoderConfig(num_slots=num_slots),
        )

    @classmethod
    def small(cls, image_size: int = 20, num_slots: int = 6) -> COMPASConfig:
        """CPU preset (ours, not the paper's): 2D Shapes at 20x20, where each cell of the 5x5
        grid is exactly one 4x4 token (25 tokens per frame); vocabulary 64, K = 6 (five objects
        and the background), 3 slot-attention iterations, a 4-layer decoder of width 128.

        It trains to beat the copy baseline on this 2-core CPU in minutes (README, "Results").
        """
        return cls(
            tokenizer=TokenizerConfig(image_size=image_size, vocab_size=64, hidden=64),
            slots=SlotEncoderConfig(num_slots=num_slots, slot_dim=64, iterations=3, embed_dim=64, mlp_hidden=128),
            transformer=TransformerConfig(layers=4, heads=4, width=128),
            reward=RewardHeadConfig(hidden=64),
            dynamics=DynamicsConfig(layers=2, heads=4, width=64),
        )

    @classmethod
    def tiny(cls) -> COMPASConfig:
        """A few-thousand-parameter model on 16x16 frames (16 tokens) for tests and smoke runs."""
        return cls(
            tokenizer=TokenizerConfig(image_size=16, vocab_size=32, hidden=16),
            slots=SlotEncoderConfig(num_slots=3, slot_dim=16, iterations=3, embed_dim=16, mlp_hidden=32),
            transformer=TransformerConfig(layers=2, heads=2, width=32, mlp_ratio=2),
            reward=RewardHeadConfig(hidden=16),
            dynamics=DynamicsConfig(layers=1, heads=2, width=16),
        )
