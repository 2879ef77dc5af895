"""The COMPAS training objective as a TorchRL ``LossModule``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_compas import keys as K
from torchrl_compas._checks import check_action, get_key
from torchrl_compas.foreground import foreground_pixels
from torchrl_compas.keys import next_key
from torchrl_compas.modules.world_model import COMPASWorldModel


def _weighted_ce(logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor | None) -> torch.Tensor:
    """Cross-entropy of ``logits [*, N, V]`` against ``target [*, N]``: the plain mean, or the
    mean weighted by ``weight [*, N]``."""
    flat = logits.reshape(-1, logits.shape[-1]).float()
    if weight is None:
        return F.cross_entropy(flat, target.reshape(-1))
    per_token = F.cross_entropy(flat, target.reshape(-1), reduction="none")
    w = weight.reshape(-1)
    return (w * per_token).sum() / w.sum()


class COMPASLoss(LossModule):
    """``L_rec + 0.2 L_t + 0.8 L_t+1`` (paper eq. 12) over a batch of transitions.

    - ``loss_reconstruction`` = ``reconstruction_coef`` x MSE of the dVAE reconstruction of frame t
      (Gumbel-softmax codes in training mode). Frame t+1 is only tokenised: every frame of a
      dataset is frame t of some pair, so reconstructing both would double the decoder cost for
      no new data.
    - ``loss_current_tokens`` = ``current_tokens_coef`` x cross-entropy of the tokens of frame t
      predicted from the slots of frame t and the learned no-op token.
    - ``loss_next_tokens`` = ``next_tokens_coef`` x cross-entropy of the tokens of frame t+1
      predicted from the slots of **frame t** and the action a_t (the public code used the slots
      of frame t+1 here, which never trains the transition it evaluates).

    An optional dVAE term against codebook collapse (not in the paper; off by default):

    - ``loss_codebook`` = ``codebook_coef`` x (log V - H(q)), with ``q`` the encoder's
      probabilities averaged over the batch and the token grid: 0 when every token is used
      equally, log V when one token takes every patch. It reaches the dVAE only. It keeps the
      codes soft (their argmax flips from step to step), so the recipe applies it during the
      first steps of a dVAE warm start only (``optim.codebook_steps``) and lets the codes
      sharpen before the transformer trains. Without it the dVAE merged two of the five 2D
      Shapes objects into one token in 2 of 4 seeds (20 px, vocabulary 64; 2 of 4 at 512); with 200 steps
      at ``0.01`` then 200 without, in none of 8, and the background stayed one token. Under
      data parallelism each rank averages the usage over its own shard (like BatchNorm
      statistics), so a DDP run with this term differs slightly from a single-process one.

    An optional reweighting of L_rec (not in the paper; off by default): with
    ``foreground_weight`` w > 1, each pixel whose colour differs from its frame's most common
    colour by more than 0.1 in some channel (:func:`~torchrl_compas.foreground.foreground_pixels`)
    counts w times in the squared error (the background keeps weight 1). A Pong ball is 3 of 4096
    pixels at 64 px: in the plain mean it weighs so little that the dVAE drew frames without it
    (fg reconstruction error 0.043 against 0.053 for painting the background, 500 steps in).

    An optional reweighting of L_t+1 (not in the paper; off by default): with
    ``changed_tokens_weight`` w > 1, each token of frame t+1 that differs from the token at its
    position in frame t counts w times in the mean cross-entropy (the mean stays a weighted
    mean, so the scale of the loss is unchanged). On 2D Shapes 2 of 25 tokens change per step:
    the dynamics live in those, while the other 23 can be learnt by reconstructing frame t.

    An optional reweighting of both token terms (not in the paper; off by default): with
    ``rare_tokens_power`` p > 0, each target token of L_t and L_t+1 counts ``f ** -p`` times,
    with ``f`` the share of the batch's target tokens (frames t and t+1 together) that carry its
    code; the means stay weighted means. Small objects are drawn with codes of their own that the
    background never uses, so the weight moves the loss from the background's few common codes
    to them: on TriFinger Stack with arms (64 px, 256 tokens a frame) a cube covers 5-6 cells
    drawn with 22-25 distinct codes, 2% of the tokens, and p = 0.5 weighs a cube's cell about 5
    times a background cell. It multiplies ``changed_tokens_weight`` where both are on.

    Two optional heads, each trained on detached slots (they never change the representation):

    - ``loss_reward`` = ``reward_coef`` x MSE between the reward head on the slots of frame t+1
      and ``("next", "reward")`` (off by default, ``reward_coef=0``; the reward key is read only
      when it is on);
    - ``loss_slot_dynamics`` = ``slot_dynamics_coef`` x MSE between the slot-space head's
      prediction from (slots_t, a_t) and the slots of frame t+1 encoded with slot attention
      initialised from slots_t (so that slot k stays object k); present when the world model
      has the head (``COMPASConfig.dynamics.kind="slots"``).

    An optional binding term (not in the paper; off by default): ``loss_slot_decoder`` =
    ``slot_decoder_coef`` x cross-entropy of the tokens of frame t under the slot encoder's
    :class:`~torchrl_compas.models.slot_decoder.SlotMixtureDecoder` (each slot predicts the tokens
    alone, the predictions mixed by the slot-attention masks; needs
    ``SlotEncoderConfig(mixture_decoder=True)``). It reaches the slot encoder only; while
    :attr:`slot_decoder_detached` is true it trains the mixture decoder alone, on detached slots
    and masks (the recipe's ``optim.slot_decoder_warmup_steps``: an untrained decoder's first
    gradients scrambled the slots it was meant to sharpen). The
    autoregressive decoder reads every slot at once, so L_t and L_t+1 never ask a slot to hold one
    object; this term does.

    Tokens are hard dVAE indices, so the token losses send no gradient into the dVAE and the
    reconstruction loss reaches only the dVAE. Detached diagnostics ride along:
    ``reconstruction_mse``, ``ce_current_tokens``, ``ce_next_tokens``, ``accuracy_current_tokens``,
    ``accuracy_next_tokens``, ``tau``.

    Args:
        world_model: built by :func:`~torchrl_compas.make_compas_world_model`.
        reconstruction_coef: weight of L_rec (1.0).
        current_tokens_coef: weight of L_t (0.2).
        next_tokens_coef: weight of L_t+1 (0.8).
        reward_coef: weight of the reward head's loss (0: off).
        slot_dynamics_coef: weight of the slot-space head's loss (used when the head exists).
        codebook_coef: weight of the codebook-usage term (0: off, the paper).
        changed_tokens_weight: weight in L_t+1 of the tokens that change from frame t (1: the paper).
        foreground_weight: weight in L_rec of the pixels unlike their frame's background (1: the paper).
        slot_decoder_coef: weight of the per-slot mixture decoder's cross-entropy (0: off, the paper).
        rare_tokens_power: exponent p of the token terms' weight ``f ** -p`` on each code's
            batch share ``f`` (0: off, the paper).

    Input keys (defaults; change with :meth:`set_keys`, which the constructor first aligns with the
    world model's keys): ``pixels [*, 3, H, W]``, ``action [*, A]``, ``("next", "pixels")``. The
    keys between components (``tokens``, ``slots``) are the world model's own
    (``world_model.keys``), not settable here.

    The coefficients are buffers that may be scheduled by plain assignment
    (``loss_fn.next_tokens_coef = 0.5``, TorchRL's ``_schedulable_buffers``); a coefficient that
    is 0 at construction switches its term off for good (its ``loss_*`` entry is absent), and so
    does ``changed_tokens_weight`` at 1 and ``rare_tokens_power`` at 0 (the plain means).

    Examples:
        >>> from torchrl.data import OneHot
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
        >>> loss_fn = COMPASLoss(wm)
        >>> px = torch.randint(0, 256, (4, 3, 16, 16), dtype=torch.uint8)
        >>> td = TensorDict({"pixels": px, "action": torch.eye(6)[:4], ("next", "pixels"): px}, batch_size=[4])
        >>> sorted(k for k in loss_fn(td).keys() if k.startswith("loss_"))
        ['loss_current_tokens', 'loss_next_tokens', 'loss_reconstruction']
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable keys (``set_keys(pixels=..., ...)``).

        Attributes:
            pixels: frame t, ``[*, 3, H, W]``; frame t+1 is read at ``("next", pixels)``.
            action: a_t, ``[*, A]``.
            reward: r_t, read at ``("next", reward)`` when ``reward_coef > 0``.
        """

        pixels: NestedKey = K.PIXELS
        action: NestedKey = K.ACTION
        reward: NestedKey = K.REWARD

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    COEFFICIENTS = (
        "reconstruction_coef",
        "current_tokens_coef",
        "next_tokens_coef",
        "reward_coef",
        "slot_dynamics_coef",
        "codebook_coef",
        "changed_tokens_weight",
        "slot_decoder_coef",
        "foreground_weight",
        "rare_tokens_power",
    )
    """The weights, in the constructor's order; each is a buffer."""
    _schedulable_buffers = frozenset(COEFFICIENTS)

    def __init__(
        self,
        world_model: COMPASWorldModel,
        *,
        reconstruction_coef: float = 1.0,
        current_tokens_coef: float = 0.2,
        next_tokens_coef: float = 0.8,
        reward_coef: float = 0.0,
        slot_dynamics_coef: float = 1.0,
        codebook_coef: float = 0.0,
        changed_tokens_weight: float = 1.0,
        slot_decoder_coef: float = 0.0,
        foreground_weight: float = 1.0,
        rare_tokens_power: float = 0.0,
    ) -> None:
        if not isinstance(world_model, COMPASWorldModel):
            raise ValueError(
                f"COMPASLoss needs a COMPASWorldModel (from make_compas_world_model); got {type(world_model).__name__}."
            )
        super().__init__()
        self.world_model = world_model
        values = (reconstruction_coef, current_tokens_coef, next_tokens_coef, reward_coef, slot_dynamics_coef,
                  codebook_coef, changed_tokens_weight, slot_decoder_coef, foreground_weight,
                  rare_tokens_power)  # fmt: skip
        for name, value in zip(self.COEFFICIENTS, values, strict=True):
            if isinstance(value, bool) or not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0; got {value}.")
            self.register_coeff_buffer(name, float(value))
        k = world_model.keys
        self.set_keys(pixels=k.pixels, action=k.action, reward=k.reward)
        self._reward_on = reward_coef > 0
        self._codebook_on = codebook_coef > 0
        self._reweighted = changed_tokens_weight != 1
        self._foreground_on = foreground_weight != 1
        self._rare_on = rare_tokens_power > 0
        self._slot_decoder_on = slot_decoder_coef > 0
        self.slot_decoder_detached = False
        if self._slot_decoder_on and self._mixture_decoder() is None:
            raise ValueError(
                f"slot_decoder_coef={slot_decoder_coef} needs a slot encoder with a mixture decoder: build the "
                "model with SlotEncoderConfig(mixture_decoder=True) (recipes: model.mixture_decoder=true)."
            )

    def _mixture_decoder(self):
        """The slot encoder's :class:`SlotMixtureDecoder`, or None."""
        network = getattr(self.world_model.slot_encoder, "encoder", None)
        return getattr(network, "mixture_decoder", None)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def set_keys(self, **kwargs) -> None:
        """Rename the input keys (``pixels``, ``action``, ``reward``). The tokens and slots the
        components exchange are the world model's keys, chosen when it is built."""
        inner = sorted({"tokens", "slots"} & set(kwargs))
        if inner:
            raise ValueError(
                f"COMPASLoss.set_keys({', '.join(f'{k}=...' for k in inner)}): the keys between components are "
                f"the world model's (world_model.keys.tokens={self.world_model.keys.tokens!r}, "
                f"slots={self.world_model.keys.slots!r}); build it with "
                f"make_compas_world_model(..., keys=COMPASKeys({inner[0]}=...)) instead."
            )
        super().set_keys(**kwargs)

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [keys.pixels, keys.action, next_key(keys.pixels)]

    @property
    def out_keys(self) -> list[str]:
        heads = (["loss_reward"] if self._reward_on else []) + (
            ["loss_slot_dynamics"] if self.world_model.slot_dynamics is not None else []
        )
        return [
            "loss_reconstruction",
            "loss_current_tokens",
            "loss_next_tokens",
            *(["loss_codebook"] if self._codebook_on else []),
            *(["loss_slot_decoder", "ce_slot_decoder"] if self._slot_decoder_on else []),
            *heads,
            "reconstruction_mse",
            "ce_current_tokens",
            "ce_next_tokens",
            "accuracy_current_tokens",
            "accuracy_next_tokens",
            "tau",
        ]

    def tokenizer_losses(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The dVAE's terms alone (``loss_reconstruction``, ``loss_codebook`` when on,
        ``reconstruction_mse``, ``tau``) on frame t: a dVAE warm start trains with these
        before the slot encoder and the transformer see any token."""
        pixels = get_key(tensordict, self.tensor_keys.pixels, "frame t [*, 3, H, W]")
        out, _, _ = self._tokenizer_terms(pixels)
        return out

    def _tokenizer_terms(self, pixels: torch.Tensor) -> tuple[TensorDictBase, torch.Tensor, torch.Tensor]:
        """The dVAE's terms, the hard tokens ``[*, N]`` and the checked frames ``[*, 3, H, W]``
        in ``[0, 1]``."""
        if pixels.ndim > 3 and pixels[..., 0, 0, 0].numel() == 0:
            raise ValueError(f"COMPASLoss got an empty batch (pixels {list(pixels.shape)}): every loss would be NaN.")
        tokenizer = self.world_model.tokenizer
        recon, tokens, target, log_probs = tokenizer.reconstruct(pixels, return_log_probs=True)
        error = (recon.float() - target.float()).pow(2)  # [*, C, H, W]
        mse = error.mean()
        rec = mse
        if self._foreground_on:
            frames = (target.float() * 255).round().to(torch.uint8).reshape(-1, *target.shape[-3:])
            fg = foreground_pixels(frames).reshape(*target.shape[:-3], 1, *target.shape[-2:])  # [*, 1, H, W]
            rec = (error * (1 + (self.foreground_weight - 1) * fg.float())).mean()
        out = TensorDict(
            {
                "loss_reconstruction": self.reconstruction_coef * rec,
                "reconstruction_mse": mse.detach(),
                "tau": tokenizer.tau.detach().clone(),
            },
            batch_size=[],
        )
        if self._codebook_on:
            usage = log_probs.float().exp().mean(dim=(0, 2, 3))  # [V]
            entropy = -(usage * usage.clamp_min(1e-12).log()).sum()
            out.set("loss_codebook", self.codebook_coef * (math.log(usage.numel()) - entropy))
        return out, tokens, target

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Compute the three weighted losses and the diagnostics.

        Args:
            tensordict: ``[*]`` transitions with ``pixels``, ``action`` and ``("next", "pixels")``.

        Returns:
            a tensordict of scalars.
        """
        keys = self.tensor_keys
        wm = self.world_model
        pixels = get_key(tensordict, keys.pixels, "frame t [*, 3, H, W]")
        next_pixels = get_key(tensordict, next_key(keys.pixels), "frame t+1 [*, 3, H, W]")
        action = get_key(tensordict, keys.action, "action a_t [*, A]")

        # dVAE: reconstruction of frame t, hard tokens of frames t and t+1.
        out, tokens, frames = self._tokenizer_terms(pixels)
        if wm.training:  # appearance keys (if the slot encoder has them): what each token looks like in the data
            wm.observe_appearance(frames, tokens)
        next_tokens = wm.tokenizer.encode(next_pixels)
        if next_tokens.shape != tokens.shape:
            raise ValueError(
                f"frame t+1 {list(next_pixels.shape)} must have the shape of frame t {list(pixels.shape)}."
            )
        lead = tokens.shape[:-1]
        action = check_action(action, wm.action_size, lead, one_hot=wm.discrete)

        # Slots of frame t through the slot encoder's keys (it may be any module).
        td = tensordict.copy()
        td.set(wm.keys.tokens, tokens)
        td = wm.slot_encoder(td)
        slots = get_key(td, wm.keys.slots, "slots written by the slot encoder")
        if self._slot_decoder_on:
            masks = get_key(td, wm.keys.slot_attention, "slot masks [*, K, N] written by the slot encoder")
            s_in, m_in = slots.reshape(-1, *slots.shape[-2:]), masks.reshape(-1, *masks.shape[-2:])
            if self.slot_decoder_detached:
                s_in, m_in = s_in.detach(), m_in.detach()
            log_p = self._mixture_decoder()(s_in, m_in)
            ce_mix = F.nll_loss(log_p.reshape(-1, log_p.shape[-1]), tokens.reshape(-1))
            out.set("loss_slot_decoder", self.slot_decoder_coef * ce_mix)
            out.set("ce_slot_decoder", ce_mix.detach())

        # Both branches, one batched pass: (slots_t, no-op) -> tokens_t; (slots_t, a_t) -> tokens_t+1.
        logits_t, logits_next = wm.transformer.paired_logits(slots, action, tokens, next_tokens)
        v = logits_t.shape[-1]
        weight_t, weight_next = self._token_weights(tokens, next_tokens, v)
        ce_t = _weighted_ce(logits_t, tokens, weight_t)
        ce_next = _weighted_ce(logits_next, next_tokens, weight_next)
        with torch.no_grad():
            # max().indices rather than argmax: same result, 4x faster on bf16 CPU logits
            acc_t = (logits_t.max(dim=-1).indices == tokens).float().mean()
            acc_next = (logits_next.max(dim=-1).indices == next_tokens).float().mean()
        out.update(
            {
                "loss_current_tokens": self.current_tokens_coef * ce_t,
                "loss_next_tokens": self.next_tokens_coef * ce_next,
                "ce_current_tokens": ce_t.detach(),
                "ce_next_tokens": ce_next.detach(),
                "accuracy_current_tokens": acc_t,
                "accuracy_next_tokens": acc_next,
            }
        )
        if self._reward_on or wm.slot_dynamics is not None:
            self._heads(out, tensordict, slots, action, next_tokens)
        return out

    def _token_weights(
        self, tokens: torch.Tensor, next_tokens: torch.Tensor, vocab: int
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Per-token weights ``[*, N]`` of L_t and L_t+1 (None: the plain mean)."""
        weight_t = weight_next = None
        if self._rare_on:
            with torch.no_grad():
                both = torch.cat([tokens.reshape(-1), next_tokens.reshape(-1)])
                share = torch.bincount(both, minlength=vocab).float() / both.numel()  # [V]; > 0 where used
                code_weight = share.clamp_min(1.0 / both.numel()).pow(-self.rare_tokens_power)
                weight_t, weight_next = code_weight[tokens], code_weight[next_tokens]
        if self._reweighted:  # the tokens that change carry the dynamics
            changed = 1 + (self.changed_tokens_weight - 1) * (next_tokens != tokens).float()
            weight_next = changed if weight_next is None else weight_next * changed
        return weight_t, weight_next

    def _heads(self, out: TensorDictBase, tensordict: TensorDictBase, slots, action, next_tokens) -> None:
        """The reward and slot-space dynamics terms, on detached slots."""
        wm = self.world_model
        keys = self.tensor_keys
        encoder = wm.slot_encoder
        if not hasattr(encoder, "encode"):
            raise ValueError(
                "The reward and slot-dynamics losses encode frame t+1 from the slots of frame t and "
                f"need a slot encoder with encode(tokens, slots=...); {type(encoder).__name__} has none."
            )
        slots_t = slots.detach()
        with torch.no_grad():  # [*, K, D], aligned with slots_t when started from them
            start = slots_t if getattr(encoder, "takes_initial_slots", True) else None
            next_slots = encoder.encode(next_tokens, slots=start)[0]
        if self._reward_on:
            target = get_key(tensordict, next_key(keys.reward), "reward r_t [*, 1]").float()
            if not bool(torch.isfinite(target).all()):
                raise ValueError(
                    f"{next_key(keys.reward)} holds NaN or inf rewards ({int((~torch.isfinite(target)).sum())} of "
                    f"{target.numel()}); the reward head needs finite targets (or reward_coef=0)."
                )
            ck = wm.keys
            td = TensorDict({next_key(ck.slots): next_slots}, batch_size=next_slots.shape[:-2])
            pred = wm.reward_model(td).get(next_key(ck.reward))
            if pred.shape != target.shape:
                if target.numel() != pred.numel():
                    raise ValueError(
                        f"('next', reward) must hold one reward per transition, shape {list(pred.shape)} (or "
                        f"{list(pred.shape[:-1])}); got {list(target.shape)}."
                    )
                target = target.reshape(pred.shape)
            out.set("loss_reward", self.reward_coef * F.mse_loss(pred.float(), target))
        if wm.slot_dynamics is not None:
            pred = wm.slot_dynamics.step(slots_t, action)
            out.set("loss_slot_dynamics", self.slot_dynamics_coef * F.mse_loss(pred.float(), next_slots.float()))
