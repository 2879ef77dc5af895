"""Collapse diagnostics: is the dVAE, the slot encoder or the decoder failing, and how?

A COMPAS run can reach a low loss and a high teacher-forced token accuracy while it has learned
nothing: the dVAE paints the background with one token (Pong), or the decoder predicts every token
from its causal prefix and ignores the slots (the slots then carry no information). The numbers
here tell these failures apart while they happen; :func:`collapse_warnings` names the one that
failed. Measured on held-out transitions in eval mode (hard dVAE codes), slot attention from one
fixed initialisation.

Foreground is defined from the pixels, not the tokens: a patch (the ``4 x 4`` pixels behind one
token) is foreground when one of its pixels differs from the frame's most common colour by more
than ``0.1`` in some channel.

Dimensions: B transitions, N tokens, K slots, D slot width, V vocabulary.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F

from torchrl_compas import keys as K
from torchrl_compas.data.dataset import COMPASDataset
from torchrl_compas.foreground import background_colour, foreground_pixels

if TYPE_CHECKING:
    from torchrl_compas.modules import COMPASWorldModel

THRESHOLDS = {
    "fg_non_background_share": 0.5,
    "slot_gap_next": 0.01,
    "mask_entropy": 0.98,
    "slot_distance_rel": 0.01,
    "object_recall": 0.5,
}
"""Limits below (above, for ``mask_entropy``) which :func:`collapse_warnings` warns."""


def _patches(foreground: torch.Tensor, patch: int) -> torch.Tensor:
    """``bool [B, N]``: ``patch x patch`` cells of ``foreground [B, H, W]`` holding a True pixel."""
    return F.max_pool2d(foreground.float().unsqueeze(1), patch).flatten(1) > 0


def foreground_patches(pixels: torch.Tensor, patch: int, threshold: float = 0.1) -> torch.Tensor:
    """``bool [B, N]``: patches of ``pixels uint8 [B, 3, H, W]`` that differ from the frame's most
    common colour by more than ``threshold`` (in [0, 1] units) somewhere.

    Examples:
        >>> px = torch.zeros(1, 3, 8, 8, dtype=torch.uint8); px[0, 0, 5, 6] = 200
        >>> foreground_patches(px, 4).tolist()
        [[False, False, False, True]]
    """
    return _patches(foreground_pixels(pixels, threshold), patch)


def _usage(tokens: torch.Tensor, vocab: int) -> tuple[int, float]:
    """Distinct tokens and usage perplexity ``exp(entropy)`` of a flat token tensor."""
    if tokens.numel() == 0:
        return 0, 0.0
    counts = torch.bincount(tokens.flatten(), minlength=vocab).double()
    prob = counts[counts > 0] / counts.sum()
    return int((counts > 0).sum()), float(torch.exp(-(prob * prob.log()).sum()))


@torch.no_grad()
def diagnose(
    world_model: COMPASWorldModel,
    dataset,
    *,
    batch_size: int = 64,
    batches: int = 2,
    seed: int = 0,
    device: torch.device | str = "cpu",
    generate: bool = True,
) -> dict[str, float]:
    """Collapse diagnostics of a COMPAS world model on held-out transitions.

    Args:
        world_model: a :class:`~torchrl_compas.COMPASWorldModel`.
        dataset: a split from :func:`~torchrl_compas.data.load_dataset` (transitions are drawn
            with a seeded sampler; the caller's RNG state is restored).
        batch_size, batches: ``batches`` draws of ``batch_size`` transitions.
        seed: transitions and the fixed slot initialisation.
        device: where the model runs.
        generate: also decode the next frame free-running (greedy), for the recall figures.

    Returns:
        a flat dict of floats:

        - ``tokens_distinct``, ``tokens_perplexity``: dVAE codebook usage over all patches;
          ``fg_tokens_distinct``, ``fg_tokens_perplexity``: over foreground patches;
          ``fg_non_background_share``: foreground patches whose token differs from their frame's
          most common token (0: the objects are painted as background);
        - ``fg_reconstruction_mse``: the dVAE's error on foreground pixels (hard tokens), beside
          ``fg_fill_mse``, the error of painting them with the background colour (a dVAE that
          drops the objects has the first about as large as the second);
        - ``accuracy_background``, ``accuracy_object``: teacher-forced next-frame token accuracy
          on background and on foreground patches of frame t+1;
        - ``slot_gap_current``, ``slot_gap_next``: teacher-forced cross-entropy with the slots
          shuffled across the batch minus with the frame's own slots (~0: the decoder ignores
          the slots);
        - ``object_recall``: greedy free-running prediction of frame t+1 from (slots_t, a_t): the
          share of its foreground patches predicted with the right token; ``changed_recall``: the
          same over the foreground patches whose token changes from t to t+1, i.e. where an
          object arrives (copying scores 0);
          ``copy_object_recall``: the first figure for the copy baseline (tokens of frame t);
        - ``mask_entropy``: entropy of the slot-attention masks over slots, per token, divided
          by ``log K`` (1: uniform masks); ``slot_distance``: mean squared difference between
          two slots of a frame, averaged over the slot dimension and the pairs;
          ``slot_distance_rel``: that divided by the mean squared slot norm per dimension
          (scale free; 0: the slots collapsed onto one another).
    """
    wm = world_model
    keys = wm.keys
    tokenizer, encoder, transformer = wm.tokenizer, wm.slot_encoder, wm.transformer
    vocab = wm.config.tokenizer.vocab_size
    was_training = wm.training
    wm.eval()
    if isinstance(dataset, COMPASDataset):  # the same transitions whatever the caller's loader batch size
        dataset = COMPASDataset(dataset.data, dataset.metadata, horizon=1, batch_size=batch_size)
    rng = torch.get_rng_state()
    try:
        rows = []
        for b in range(batches):
            torch.manual_seed(seed * 7_919 + b)
            rows.append(dataset.sample_transitions().reshape(-1))
        batch = torch.cat(rows)[: batch_size * batches].to(device)
    finally:
        torch.set_rng_state(rng)
    try:
        with wm.fixed_slot_init(seed + 1):
            pixels, next_pixels = batch.get(keys.pixels), batch.get((K.NEXT, keys.pixels))
            action = batch.get(keys.action).float()
            tokens, next_tokens = tokenizer.encode(pixels), tokenizer.encode(next_pixels)
            n = tokens.shape[-1]
            patch = pixels.shape[-1] // int(round(math.sqrt(n)))
            background = background_colour(pixels)
            fg_px = foreground_pixels(pixels, background=background)  # [B, H, W]
            fg, next_fg = _patches(fg_px, patch), foreground_patches(next_pixels, patch)
            slots, attn = encoder.encode(tokens)
            shuffled = slots.roll(1, dims=0)  # every row gets another transition's slots

            out: dict[str, float] = {}
            out["tokens_distinct"], out["tokens_perplexity"] = _usage(tokens, vocab)
            out["fg_tokens_distinct"], out["fg_tokens_perplexity"] = _usage(tokens[fg], vocab)
            mode_token = tokens.mode(dim=1).values.unsqueeze(1)
            out["fg_non_background_share"] = _share((tokens != mode_token)[fg])
            # does the dVAE keep the objects? its error on foreground pixels against painting them
            # with the frame's background colour
            x = pixels.float() / 255.0
            if fg_px.any():
                recon = tokenizer.decode(tokens).float()
                fill = (background.float() / 255.0).expand_as(x)
                out["fg_reconstruction_mse"] = float((recon - x).pow(2).mean(1)[fg_px].mean())
                out["fg_fill_mse"] = float((fill - x).pow(2).mean(1)[fg_px].mean())
            else:
                out["fg_reconstruction_mse"] = out["fg_fill_mse"] = float("nan")

            ce = {}
            for name, s in (("own", slots), ("shuffled", shuffled)):
                logits_t, logits_next = transformer.paired_logits(s, action, tokens, next_tokens)
                ce[name] = (
                    float(F.cross_entropy(logits_t.flatten(0, 1).float(), tokens.flatten())),
                    float(F.cross_entropy(logits_next.flatten(0, 1).float(), next_tokens.flatten())),
                )
                if name == "own":
                    right = logits_next.max(dim=-1).indices == next_tokens
                    out["accuracy_background"] = _share(right[~next_fg])
                    out["accuracy_object"] = _share(right[next_fg])
            out["slot_gap_current"] = ce["shuffled"][0] - ce["own"][0]
            out["slot_gap_next"] = ce["shuffled"][1] - ce["own"][1]

            if generate:
                predicted = transformer.generate(slots, action)
                out["object_recall"] = _share((predicted == next_tokens)[next_fg])
                out["changed_recall"] = _share((predicted == next_tokens)[next_fg & (next_tokens != tokens)])
                out["copy_object_recall"] = _share((tokens == next_tokens)[next_fg])

            k_slots = attn.shape[-2]
            p = attn.float().clamp_min(1e-12)
            entropy = -(p * p.log()).sum(dim=-2) / math.log(k_slots) if k_slots > 1 else torch.zeros(1)
            out["mask_entropy"] = float(entropy.mean())
            s = slots.float()
            diff = (s.unsqueeze(-2) - s.unsqueeze(-3)).pow(2).mean(-1)  # [B, K, K]
            pairs = k_slots * (k_slots - 1)
            out["slot_distance"] = float(diff.sum((-1, -2)).mean() / max(pairs, 1))
            out["slot_distance_rel"] = out["slot_distance"] / max(float(s.pow(2).mean()), 1e-12)
    finally:
        wm.train(was_training)
    return out


def _share(mask: torch.Tensor) -> float:
    """Mean of a bool tensor; NaN when it is empty (e.g. no foreground in the batch)."""
    return float(mask.float().mean()) if mask.numel() else float("nan")


def collapse_warnings(diagnostics: dict[str, Any]) -> list[str]:
    """One sentence per failed diagnostic of :func:`diagnose` (empty: nothing collapsed).

    Examples:
        >>> collapse_warnings({"tokens_distinct": 1, "slot_gap_next": 0.0})[0][:24]
        'dVAE codebook collapse: '
    """
    d, t = diagnostics, THRESHOLDS
    found = []

    def bad(name: str, above: bool = False) -> bool:
        value = d.get(name)
        if value is None or value != value:  # missing or NaN
            return False
        return value > t[name] if above else value < t[name]

    fill = d.get("fg_fill_mse")
    drops = fill is not None and fill == fill and d.get("fg_reconstruction_mse", 0.0) > 0.5 * fill
    failed = []  # name only the parts of the codebook check that failed
    if d.get("tokens_distinct", 2) <= 1:
        failed.append(f"{d.get('tokens_distinct')} distinct token(s)")
    if bad("fg_non_background_share"):
        failed.append(
            f"{d['fg_non_background_share']:.2f} of foreground patches get a non-background token "
            f"(< {t['fg_non_background_share']})"
        )
    if drops:
        failed.append(
            f"foreground reconstruction error {d['fg_reconstruction_mse']:.4f} vs {fill:.4f} for painting "
            "the background (> half of it)"
        )
    if failed:
        found.append("dVAE codebook collapse: " + ", ".join(failed) + ": the objects are lost.")
    if bad("slot_gap_next"):
        found.append(
            f"the decoder ignores the slots: slot-dependence gap {d['slot_gap_next']:.4f} nats "
            f"(< {t['slot_gap_next']}; CE with shuffled slots minus CE with the frame's own)."
        )
    if bad("mask_entropy", above=True):
        found.append(
            f"slot masks are uniform: normalised entropy over slots {d['mask_entropy']:.3f} "
            f"(> {t['mask_entropy']}): no slot binds an object."
        )
    if bad("slot_distance_rel"):
        found.append(
            f"slots collapsed onto each other: relative pairwise slot distance {d['slot_distance_rel']:.4f} "
            f"(< {t['slot_distance_rel']})."
        )
    if bad("object_recall"):
        found.append(
            f"free-running generation misses the objects: greedy next-frame object-token recall "
            f"{d['object_recall']:.2f} (< {t['object_recall']}; copying the frame gets "
            f"{d.get('copy_object_recall', float('nan')):.2f})."
        )
    return found
