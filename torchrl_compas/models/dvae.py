"""Discrete VAE tokenizer (paper Tables 5 and 6).

Dimensions: B batch, C = 3 channels, H = W image side, h = w = H / 4 token grid, N = h * w tokens,
V vocabulary.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from torchrl_compas.config import TokenizerConfig


def _conv_stack(c_in: int, c_hidden: int, c_out: int, first_kernel: int, first_stride: int = 1):
    """One decoder stage of Table 6 before its PixelShuffle: a ``first_kernel`` conv and two 1x1
    convs, each followed by ReLU, then a 1x1 conv to ``c_out`` (its ReLU is added by the caller)."""
    return [
        nn.Conv2d(c_in, c_hidden, first_kernel, first_stride, padding=(first_kernel - first_stride) // 2),
        nn.ReLU(),
        nn.Conv2d(c_hidden, c_hidden, 1),
        nn.ReLU(),
        nn.Conv2d(c_hidden, c_hidden, 1),
        nn.ReLU(),
        nn.Conv2d(c_hidden, c_out, 1),
    ]


class DVAE(nn.Module):
    """dVAE that maps frames to a grid of discrete tokens and back.

    Encoder (Table 5): Conv 4x4 stride 4, four 1x1 convs (ReLU), 1x1 conv to ``V`` logits. The
    table lists a ReLU after the logit layer; we leave the logits linear (as SLATE does), since a
    ReLU there only clips the negative half of every logit.
    Decoder (Table 6): [Conv 3x3, 1x1, 1x1, 1x1 to 4C (ReLU), PixelShuffle x2] twice, then 1x1 to
    RGB; with ``cfg.local_decoder`` the two 3x3 convolutions are 1x1, so that each token decodes
    to its own patch.

    Args:
        cfg: the tokenizer configuration.

    Examples:
        >>> dvae = DVAE(TokenizerConfig(image_size=16, vocab_size=32, hidden=16))
        >>> logits = dvae.encode(torch.rand(2, 3, 16, 16))   # [B, V, h, w]
        >>> tuple(logits.shape)
        (2, 32, 4, 4)
        >>> tuple(dvae.decode_tokens(logits.argmax(1).flatten(1)).shape)
        (2, 3, 16, 16)
    """

    def __init__(self, cfg: TokenizerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c, v, hid = cfg.hidden, cfg.vocab_size, cfg.hidden
        k = 1 if cfg.local_decoder else 3
        self.encoder = nn.Sequential(
            nn.Conv2d(cfg.channels, c, 4, 4),
            nn.ReLU(),
            *[m for _ in range(4) for m in (nn.Conv2d(c, c, 1), nn.ReLU())],
            nn.Conv2d(c, v, 1),
        )
        self.decoder = nn.Sequential(
            *_conv_stack(v, hid, hid * 4, k),
            nn.ReLU(),
            nn.PixelShuffle(2),
            *_conv_stack(hid, hid, hid * 4, k),
            nn.ReLU(),
            nn.PixelShuffle(2),
            nn.Conv2d(hid, cfg.channels, 1),
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                # He init with zero biases (as SLATE): PyTorch's default shrinks the signal ~3x
                # per layer, so that at init every frame maps to the same token.
                nn.init.kaiming_uniform_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)
        # channels-last convolutions: 1.3x (fp32) to 1.5x (bf16) faster on CPU (oneDNN)
        self.to(memory_format=torch.channels_last)

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """Log-probabilities over the vocabulary.

        Args:
            pixels: ``[B, C, H, W]`` float in ``[0, 1]`` (centred to ``[-1, 1]`` inside).

        Returns:
            ``[B, V, h, w]`` log-softmax logits.
        """
        return F.log_softmax(self.encoder[-1](self.features(pixels)), dim=1)

    def features(self, pixels: torch.Tensor) -> torch.Tensor:
        """The encoder's last hidden features ``[B, c, h, w]`` (what the logit layer reads) of
        ``pixels [B, C, H, W]`` in ``[0, 1]``."""
        # Centred input: with [0, 1] input the zero-bias ReLU encoder is positively homogeneous
        # (a frame and a darker copy get the same tokens) and uses few tokens at init.
        x = (pixels * 2.0 - 1.0).contiguous(memory_format=torch.channels_last)
        return self.encoder[:-1](x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Reconstruct frames from (relaxed) one-hot codes.

        Args:
            z: ``[B, V, h, w]`` one-hot or Gumbel-softmax codes.

        Returns:
            ``[B, C, H, W]`` reconstruction (not clamped).
        """
        return self.decoder(z)

    def relaxed_codes(self, log_probs: torch.Tensor, tau: float, noise: bool = True) -> torch.Tensor:
        """Gumbel-softmax sample ``[B, V, h, w]`` at temperature ``tau`` (differentiable).

        Same distribution as ``F.gumbel_softmax(hard=False)``; the noise comes from ``rand`` and
        two logs, 3x faster on CPU than ``exponential_``. ``noise=False`` gives the deterministic
        tempered softmax (for exactly reproducible runs).
        """
        if not noise:
            return (log_probs / tau).softmax(dim=1)
        u = torch.rand_like(log_probs, dtype=torch.float32).clamp_(1e-10, 1.0 - 1e-7)
        gumbel = -torch.log(-torch.log(u))
        return ((log_probs + gumbel.to(log_probs.dtype)) / tau).softmax(dim=1)

    def tokens_from_log_probs(self, log_probs: torch.Tensor) -> torch.Tensor:
        """Hard token indices ``int64 [B, N]`` (row-major over the grid), carrying no gradient."""
        # max().indices: same first-maximum rule as argmax, 2.5x (fp32) to 4x (bf16) faster on CPU
        return log_probs.detach().max(dim=1).indices.flatten(1)

    def codes_from_tokens(self, tokens: torch.Tensor, dtype: torch.dtype | None = None) -> torch.Tensor:
        """One-hot codes ``[B, V, h, w]`` for token indices ``[B, N]``."""
        b, n = tokens.shape
        g = self.cfg.grid_size
        if n != g * g:
            raise ValueError(
                f"tokens must have N={g * g} entries per frame for image_size={self.cfg.image_size}; "
                f"got shape {list(tokens.shape)}."
            )
        dtype = dtype or self.decoder[0].weight.dtype
        one_hot = F.one_hot(tokens, self.cfg.vocab_size).to(dtype)  # [B, N, V]
        return one_hot.view(b, g, g, self.cfg.vocab_size).permute(0, 3, 1, 2)  # channels-last

    def decode_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        """Decode hard tokens ``[B, N]`` into frames ``[B, C, H, W]`` clamped to ``[0, 1]``."""
        return self.decode(self.codes_from_tokens(tokens)).clamp(0.0, 1.0)
