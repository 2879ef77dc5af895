"""Dead-code splitting for the dVAE (not in the paper): unused tokens take over the worst-drawn cells.

A dVAE trained on frames where an object covers a handful of pixels (Pong's ball is one pixel at
64x64) draws it with another object's token: the few pixels it gets wrong cost little next to
the whole frame, and an unused code never receives the gradient that would teach the decoder a
new patch, so nothing ever moves the object off the shared token. Splitting fixes that as k-means
codebooks do: an unused code ``v`` is handed the cells nearest the worst-reconstructed cell
``c*`` among those of its token ``a``:

- the cells it takes are those of ``a`` nearer (in the encoder's features) to ``c*`` than to
  the mean of ``a``'s cells;
- the encoder's logit row of ``v`` is fitted (20 L-BFGS iterations of a class-balanced
  logistic loss over the batch's cells, every other weight fixed) so that ``v`` wins on those
  cells and on no other cell, starting from ``a``'s row plus a step towards ``c*`` that ties
  ``v`` and ``a`` halfway and puts ``v`` :data:`SPLIT_MARGIN` ahead at ``c*``;
- the decoder's input weights of ``v`` become ``a``'s, so the cells ``v`` takes are drawn as
  before the split, and the reconstruction loss then teaches ``v`` its own patch.

Dimensions: B batch, c encoder width, h = w token grid, V vocabulary.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchrl_compas.models.dvae import DVAE

SPLIT_MARGIN = 3.0
"""Logit lead (nats) of a new code over its source at the cell it was split towards."""


@torch.no_grad()
def split_dead_codes(dvae: DVAE, pixels: torch.Tensor, max_splits: int, min_error: float) -> list[tuple[int, int]]:
    """Split up to ``max_splits`` codes unused in ``pixels`` towards the worst-drawn cells.

    Each split takes the cell with the largest reconstruction error (mean squared error over its
    patch, hard tokens) among cells not yet claimed by an earlier split of this call, stops when
    that error is at most ``min_error``, and claims the cells that switch to the new code.

    Args:
        dvae: the tokenizer's network; its encoder's logit layer and decoder's first layer change
            in place.
        pixels: ``[B, C, H, W]`` frames in ``[0, 1]``.
        max_splits: at most this many codes split.
        min_error: cells drawn at most this badly (per-value squared error) are left alone.

    Returns:
        ``(source, new)`` code pairs, in the order split.
    """
    if max_splits < 0 or not min_error >= 0:
        raise ValueError(f"split_dead_codes needs max_splits >= 0 and min_error >= 0; got {max_splits}, {min_error}.")
    feats = dvae.features(pixels).float()  # [B, c, h, w]
    logit_layer = dvae.encoder[-1]
    logits = logit_layer(feats.to(logit_layer.weight.dtype)).float()  # [B, V, h, w]
    tokens = logits.argmax(dim=1)  # [B, h, w]
    recon = dvae.decode_tokens(tokens.flatten(1)).float()  # [B, C, H, W]
    p = pixels.shape[-1] // tokens.shape[-1]
    error = (recon - pixels.float()).pow(2).mean(1)  # [B, H, W]
    cell_error = error.unfold(1, p, p).unfold(2, p, p).mean((-1, -2)).flatten()  # [B * h * w]
    flat_feats = feats.permute(0, 2, 3, 1).reshape(-1, feats.shape[1])  # [B * h * w, c]
    flat_tokens = tokens.flatten()
    v = logits.shape[1]
    dead = (torch.bincount(flat_tokens, minlength=v) == 0).nonzero().flatten().tolist()
    claimed = torch.zeros_like(flat_tokens, dtype=torch.bool)
    decoder_in = dvae.decoder[0].weight  # [hid, V, k, k]
    splits = []
    for new in dead[:max_splits]:
        worst = cell_error.masked_fill(claimed, -1.0).argmax()
        if cell_error[worst] <= min_error:
            break
        source = int(flat_tokens[worst])
        members = flat_tokens == source
        centre = flat_feats[members].mean(0)
        u = flat_feats[worst] - centre  # [c]
        gap = u.pow(2).sum()
        if gap <= 1e-12:  # the worst cell looks like its token's mean: nothing to split along
            claimed |= members
            continue
        midpoint = 0.5 * (centre + flat_feats[worst])
        takes = members & ((flat_feats - midpoint) @ u > 0)
        takes[worst] = True
        w, b = _fit_logit_row(logit_layer, flat_feats, takes, new, source, u, midpoint)
        logit_layer.weight[new] = w.view_as(logit_layer.weight[new]).to(logit_layer.weight.dtype)
        logit_layer.bias[new] = b.to(logit_layer.bias.dtype)
        decoder_in[:, new] = decoder_in[:, source]
        claimed |= takes
        flat_tokens = torch.where(takes, new, flat_tokens)
        splits.append((source, new))
    return splits


def _fit_logit_row(layer, feats, takes, new, source, u, midpoint, iterations: int = 20):
    """Weights ``[c]`` and bias of logit row ``new`` such that it wins on the cells ``takes [M]``
    and nowhere else (features ``feats [M, c]``).

    Where the cells are separable the logistic loss has no minimum and the row would grow for
    ever; the fixed iteration count bounds it. (A squared hinge that stops at the margin bound
    the ball worse on Pong: own slot 0.66 against 0.89, seed 0.)"""
    weight = layer.weight.detach().flatten(1).float()  # [V, c]
    bias = layer.bias.detach().float()
    scale = 2.0 * SPLIT_MARGIN / u.pow(2).sum()
    w = (weight[source] + scale * u).clone().requires_grad_(True)
    b = (bias[source] - scale * (u @ midpoint)).clone().requires_grad_(True)
    others = torch.arange(weight.shape[0], device=weight.device) != new
    rest = (feats @ weight[others].T + bias[others]).logsumexp(1)  # [M]: every other code, fixed
    target = takes.float()
    pos = target / target.sum()
    neg = (1 - target) / (1 - target).sum().clamp_min(1.0)

    def closure():
        opt.zero_grad()
        margin = feats @ w + b - rest  # log-odds of the new code against all the others
        loss = -(pos * F.logsigmoid(margin) + neg * F.logsigmoid(-margin)).sum()
        loss.backward()
        return loss

    with torch.enable_grad():
        opt = torch.optim.LBFGS([w, b], max_iter=iterations, line_search_fn="strong_wolfe")
        opt.step(closure)
    return w.detach(), b.detach()
