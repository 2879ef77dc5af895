"""Pixel and mask metrics: MSE, PSNR, foreground ARI."""

from __future__ import annotations

import torch


def mse(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image mean squared error ``[*]`` of frames ``[*, C, H, W]`` in ``[0, 1]`` (uint8 is scaled)."""
    p, t = _unit(prediction), _unit(target)
    return (p - t).pow(2).flatten(-3).mean(-1)


def psnr(prediction: torch.Tensor, target: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    """Per-image PSNR in dB ``[*]`` for frames in ``[0, 1]``: ``10 log10(1 / MSE)`` (identical
    frames give ``10 log10(1 / eps)`` = 100 dB). Average it over images only knowingly: one
    identical frame lifts the mean by tens of dB; :func:`psnr_of_mean_mse` is what reports use."""
    return 10.0 * torch.log10(1.0 / mse(prediction, target).clamp_min(eps))


def psnr_of_mean_mse(prediction: torch.Tensor, target: torch.Tensor, eps: float = 1e-10) -> float:
    """PSNR in dB of the MSE averaged over every image (torchmetrics' convention), for frames
    ``[*, C, H, W]`` in ``[0, 1]``.

    Examples:
        >>> a, b = torch.zeros(2, 3, 4, 4), torch.zeros(2, 3, 4, 4)
        >>> b[0] += 0.1  # MSE 0.01 and 0: per-image PSNR 20 and 100 dB, of the mean MSE 23 dB
        >>> round(psnr_of_mean_mse(b, a), 2), [round(float(v)) for v in psnr(b, a)]
        (23.01, [20, 100])
    """
    return float(10.0 * torch.log10(1.0 / mse(prediction, target).mean().clamp_min(eps)))


def _unit(x: torch.Tensor) -> torch.Tensor:
    return x.float() / 255.0 if x.dtype == torch.uint8 else x.float()


def fg_ari(true_labels: torch.Tensor, pred_labels: torch.Tensor, background: int = 0) -> torch.Tensor:
    """Adjusted Rand index over foreground pixels, per image.

    Args:
        true_labels: ``int [B, H, W]`` ground-truth object ids (``background`` is ignored).
        pred_labels: ``int [B, H, W]`` predicted segment ids (e.g. the argmax slot per pixel).
        background: the ground-truth id left out.

    Returns:
        ``[B]`` ARI in ``[-1, 1]``; 1 where the two partitions of the foreground agree up to
        renaming (also when both put all foreground pixels in one segment); NaN for an image
        without foreground.
    """
    if true_labels.shape != pred_labels.shape:
        raise ValueError(
            f"label maps must have the same shape; got {list(true_labels.shape)} and {list(pred_labels.shape)}."
        )
    b = true_labels.shape[0]
    t = true_labels.reshape(b, -1).long()
    p = pred_labels.reshape(b, -1).long()
    fg = (t != background).double()
    nt, np_ = int(t.max()) + 1, int(p.max()) + 1
    t1 = torch.nn.functional.one_hot(t, nt).double() * fg[..., None]  # [B, N, T]
    p1 = torch.nn.functional.one_hot(p, np_).double()  # [B, N, S]
    n_ij = t1.transpose(1, 2) @ p1  # [B, T, S]
    a, c = n_ij.sum(2), n_ij.sum(1)
    n = fg.sum(1)

    def comb2(x):
        return x * (x - 1) / 2

    index = comb2(n_ij).sum((1, 2))
    sum_a, sum_c = comb2(a).sum(1), comb2(c).sum(1)
    expected = sum_a * sum_c / comb2(n).clamp_min(1e-12)
    maximum = (sum_a + sum_c) / 2
    denom = maximum - expected
    ari = torch.where(
        denom.abs() < 1e-12,
        torch.ones_like(denom),
        (index - expected) / denom.where(denom.abs() >= 1e-12, torch.ones_like(denom)),
    )
    return ari.where(n > 0, torch.full_like(ari, float("nan"))).float()
