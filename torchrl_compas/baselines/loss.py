"""C-SWM's contrastive loss as a TorchRL ``LossModule``.

Dimensions: B batch, K objects, D embedding.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_compas import keys as K
from torchrl_compas._checks import get_key
from torchrl_compas.baselines.world_model import CSWMWorldModel
from torchrl_compas.keys import next_key


def energy(z: torch.Tensor, target: torch.Tensor, sigma: float) -> torch.Tensor:
    """C-SWM's energy ``0.5 / sigma^2 * ||z_k - target_k||^2`` averaged over objects:
    ``[B, K, D]`` x2 -> ``[B]``."""
    return (0.5 / sigma**2) * (z - target).pow(2).sum(dim=-1).mean(dim=-1)


def hinge_loss(positive: torch.Tensor, negative: torch.Tensor, hinge: float) -> torch.Tensor:
    """``mean(positive) + mean(max(0, hinge - negative))`` for energies ``[B]``."""
    return positive.mean() + (hinge - negative).clamp_min(0.0).mean()


class CSWMLoss(LossModule):
    """Contrastive hinge loss of C-SWM (Kipf et al., 2020).

    With ``z = enc(x_t)``, ``z' = enc(x_t+1)`` and negatives ``z~`` the embeddings of other
    samples of the batch (a random permutation, as C-SWM):

    - ``loss_transition = mean E(z + T(z, a), z')``;
      for hard action attention, the expectation over which object receives the action,
      ``mean sum_i w_i E(next_i, z')``;
    - ``loss_negative = mean max(0, hinge - E(z~, z'))``.

    Their sum is the C-SWM loss. Diagnostics: ``energy_positive``, ``energy_negative`` and,
    with attention, ``attention_max`` (mean largest attention weight).

    Args:
        world_model: from :func:`~torchrl_compas.baselines.make_cswm_world_model`.
        sigma: the energy scale; defaults to the model config's (C-SWM: 0.5).
        hinge: the margin of the negative term; defaults to the model config's (C-SWM: 1.0).
    """

    @dataclass
    class _AcceptedKeys:
        pixels: NestedKey = K.PIXELS
        action: NestedKey = K.ACTION

    default_keys = _AcceptedKeys

    def __init__(self, world_model: CSWMWorldModel, *, sigma: float | None = None, hinge: float | None = None) -> None:
        super().__init__()
        self.world_model = world_model
        cfg = world_model.config
        self.sigma = float(cfg.sigma if sigma is None else sigma)
        self.hinge = float(cfg.hinge if hinge is None else hinge)
        k = world_model.keys
        self.set_keys(pixels=k.pixels, action=k.action)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.pixels, self.tensor_keys.action, next_key(self.tensor_keys.pixels)]

    @property
    def out_keys(self) -> list[str]:
        return ["loss_transition", "loss_negative", "energy_positive", "energy_negative", "attention_max"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        keys = self.tensor_keys
        wm = self.world_model
        pixels = get_key(tensordict, keys.pixels, "frame t [*, C, H, W]")
        next_pixels = get_key(tensordict, next_key(keys.pixels), "frame t+1 [*, C, H, W]")
        action = get_key(tensordict, keys.action, "action a_t [*, A]")
        both, _ = wm.encoder.encode(torch.cat([pixels.reshape(-1, *pixels.shape[-3:]),
                                               next_pixels.reshape(-1, *next_pixels.shape[-3:])]))  # fmt: skip
        z, z_next = both.chunk(2, dim=0)
        b = z.shape[0]
        action = action.reshape(b, -1)
        net = wm.dynamics
        weights = None
        if net.mode == "hard":
            nxt, weights = net.hard_assignments(z, action.to(z.dtype))  # [B, K, K, D], [B, K]
            per_choice = energy(nxt, z_next.unsqueeze(1), self.sigma)  # [B, K]
            positive = (weights * per_choice).sum(dim=-1)
        else:
            positive = energy(wm.transition.step(z, action), z_next, self.sigma)
            weights = net.attention_weights(z, action)
        perm = torch.randperm(b, device=z.device)
        negative = energy(z[perm], z_next, self.sigma)
        out = TensorDict(
            {
                "loss_transition": positive.mean(),
                "loss_negative": (self.hinge - negative).clamp_min(0.0).mean(),
                "energy_positive": positive.detach().mean(),
                "energy_negative": negative.detach().mean(),
                "attention_max": weights.detach().max(dim=-1).values.mean()
                if weights is not None
                else torch.tensor(1.0),
            },
            batch_size=[],
        )
        return out
