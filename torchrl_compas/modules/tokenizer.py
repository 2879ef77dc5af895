"""TensorDict wrapper of the dVAE tokenizer."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_compas import keys as K
from torchrl_compas._checks import check_pixels, check_tokens, fold, get_key, unfold
from torchrl_compas.models.dvae import DVAE


class TokenizerModule(TensorDictModuleBase):
    """Frames to dVAE tokens (and, optionally, their reconstruction).

    Reads ``pixels [*, 3, H, W]`` (uint8, or float in ``[0, 1]``) and writes ``tokens int64 [*, N]``;
    with ``reconstruction_key`` it also writes the reconstruction ``[*, 3, H, W]``: decoded from a
    Gumbel-softmax sample at temperature :attr:`tau` in training mode, from the hard tokens in eval
    mode. Tokens are hard indices and carry no gradient.

    Args:
        dvae: the network.
        pixels_key: input frames.
        tokens_key: output token indices.
        reconstruction_key: output reconstruction, or None to skip decoding.
        tau: initial Gumbel temperature (a buffer: the training recipe anneals it with
            :meth:`set_tau` along its schedule, ``optim.tau_*``).
        gumbel_noise: sample Gumbel noise in training mode (False: a deterministic tempered
            softmax, for exactly reproducible runs).

    Examples:
        >>> from torchrl_compas.config import TokenizerConfig
        >>> from tensordict import TensorDict
        >>> tok = TokenizerModule(DVAE(TokenizerConfig(image_size=16, vocab_size=32, hidden=16)))
        >>> td = tok(TensorDict(pixels=torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8), batch_size=[2]))
        >>> td["tokens"].shape
        torch.Size([2, 16])
    """

    def __init__(
        self,
        dvae: DVAE,
        *,
        pixels_key: NestedKey = K.PIXELS,
        tokens_key: NestedKey = K.TOKENS,
        reconstruction_key: NestedKey | None = None,
        tau: float = 1.0,
        gumbel_noise: bool = True,
    ) -> None:
        super().__init__()
        self.dvae = dvae
        self.gumbel_noise = gumbel_noise
        self.cfg = dvae.cfg
        self.pixels_key = pixels_key
        self.tokens_key = tokens_key
        self.reconstruction_key = reconstruction_key
        self.in_keys = [pixels_key]
        self.out_keys = [tokens_key] + ([reconstruction_key] if reconstruction_key is not None else [])
        self.register_buffer("tau", torch.tensor(1.0))
        self.set_tau(tau)

    def set_tau(self, tau: float) -> None:
        """Set the Gumbel-softmax temperature (> 0)."""
        if not tau > 0:
            raise ValueError(f"Gumbel temperature must be > 0; got tau={tau}.")
        self.tau.fill_(float(tau))

    def to_float(self, pixels: torch.Tensor) -> torch.Tensor:
        """Checked frames as float in ``[0, 1]``, ``[*, 3, H, W]``."""
        x = check_pixels(pixels, self.cfg.image_size, self.cfg.channels)
        return x.to(self.tau.dtype)

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """``pixels [*, 3, H, W]`` -> hard ``tokens int64 [*, N]`` (no gradient)."""
        x, lead = fold(self.to_float(pixels), 3)
        with torch.no_grad():
            tokens = self.dvae.tokens_from_log_probs(self.dvae.encode(x))
        return unfold(tokens, lead)

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """``tokens [*, N]`` -> frames ``[*, 3, H, W]`` in ``[0, 1]``."""
        tokens = check_tokens(tokens, self.cfg.num_tokens, self.cfg.vocab_size)
        z, lead = fold(tokens, 1)
        return unfold(self.dvae.decode_tokens(z), lead)

    def reconstruct(self, pixels: torch.Tensor, *, return_log_probs: bool = False) -> tuple[torch.Tensor, ...]:
        """Encode and decode frames.

        Args:
            pixels: ``[*, 3, H, W]``.
            return_log_probs: also return the encoder's log-probabilities ``[B, V, h, w]``
                (leading dims folded into ``B``; with their graph), e.g. for a codebook term.

        Returns:
            ``(reconstruction [*, 3, H, W], tokens int64 [*, N], target float [*, 3, H, W])``, and
                with ``return_log_probs`` the log-probabilities fourth. The reconstruction keeps
                its graph to the dVAE parameters (Gumbel-softmax sample in training mode, hard
                one-hot codes in eval mode); ``target`` is the checked input.
        """
        target = self.to_float(pixels)
        x, lead = fold(target, 3)
        log_probs = self.dvae.encode(x)
        tokens = self.dvae.tokens_from_log_probs(log_probs)
        if self.training:
            z = self.dvae.relaxed_codes(log_probs, float(self.tau), noise=self.gumbel_noise)
        else:
            z = self.dvae.codes_from_tokens(tokens, dtype=log_probs.dtype)
        recon = self.dvae.decode(z)
        if return_log_probs:
            return unfold(recon, lead), unfold(tokens, lead), target, log_probs
        return unfold(recon, lead), unfold(tokens, lead), target

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pixels = get_key(tensordict, self.pixels_key, "frames [*, 3, H, W]")
        if self.reconstruction_key is None:
            tensordict.set(self.tokens_key, self.encode(pixels))
        else:
            recon, tokens, _ = self.reconstruct(pixels)
            tensordict.set(self.tokens_key, tokens)
            tensordict.set(self.reconstruction_key, recon)
        return tensordict
