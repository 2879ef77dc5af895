"""C-SWM's object extractor (a CNN with one feature map per object) and object encoder (an MLP).

Dimensions: B batch, C channels, H = W image side, K objects, S feature-map side, D embedding.
"""

from __future__ import annotations

import torch
from torch import nn

from torchrl_compas.baselines.config import CSWMConfig


def _extractor(cfg: CSWMConfig) -> nn.Sequential:
    c, h, k = cfg.channels, cfg.hidden_dim // 16, cfg.num_objects
    if cfg.encoder == "small":
        cell = cfg.image_size // 5
        return nn.Sequential(
            nn.Conv2d(c, h, cell, stride=cell), nn.BatchNorm2d(h), nn.ReLU(), nn.Conv2d(h, k, 1), nn.Sigmoid()
        )
    if cfg.encoder == "medium":
        return nn.Sequential(
            nn.Conv2d(c, h, 9, padding=4), nn.BatchNorm2d(h), nn.LeakyReLU(), nn.Conv2d(h, k, 5, stride=5), nn.Sigmoid()
        )
    layers: list[nn.Module] = []
    for i in range(3):
        layers += [nn.Conv2d(c if i == 0 else h, h, 3, padding=1), nn.BatchNorm2d(h), nn.ReLU()]
    return nn.Sequential(*layers, nn.Conv2d(h, k, 3, padding=1), nn.Sigmoid())


class ObjectEncoder(nn.Module):
    """Frames ``[B, C, H, W]`` in ``[0, 1]`` -> object embeddings ``[B, K, D]``.

    The extractor's ``K`` sigmoid feature maps ``[B, K, S, S]`` (one per object; read them with
    :meth:`feature_maps`, which ``ObjectEncoderModule`` writes at ``slot_attention``) are flattened
    and encoded by one MLP shared by the objects:
    ``Linear(S*S, F) - ReLU - Linear(F, F) - LayerNorm - ReLU - Linear(F, D)``, as C-SWM.

    Examples:
        >>> enc = ObjectEncoder(CSWMConfig.tiny())
        >>> tuple(enc(torch.rand(2, 3, 20, 20)).shape)
        (2, 5, 2)
    """

    def __init__(self, cfg: CSWMConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.extractor = _extractor(cfg)
        f, s = cfg.hidden_dim, cfg.feature_size
        self.mlp = nn.Sequential(
            nn.Linear(s * s, f), nn.ReLU(), nn.Linear(f, f), nn.LayerNorm(f), nn.ReLU(), nn.Linear(f, cfg.embedding_dim)
        )
        # channels-last convolutions: 1.4x faster training of the medium encoder on CPU (oneDNN)
        self.extractor.to(memory_format=torch.channels_last)

    def feature_maps(self, pixels: torch.Tensor) -> torch.Tensor:
        """``[B, C, H, W]`` -> per-object maps ``[B, K, S, S]`` in ``(0, 1)``."""
        return self.extractor(pixels.contiguous(memory_format=torch.channels_last))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        maps = self.feature_maps(pixels)
        return self.mlp(maps.flatten(2))
