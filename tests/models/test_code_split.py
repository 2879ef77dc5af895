from __future__ import annotations

import pytest
import torch

from torchrl_compas import TokenizerConfig
from torchrl_compas.models import DVAE
from torchrl_compas.models.code_split import SPLIT_MARGIN, split_dead_codes


def _setup(local: bool = True, seed: int = 0):
    torch.manual_seed(seed)
    dvae = DVAE(TokenizerConfig(image_size=16, vocab_size=32, hidden=16, local_decoder=local))
    frames = torch.rand(4, 3, 16, 16)
    return dvae, frames


def _state(dvae, frames):
    with torch.no_grad():
        logits = dvae.encoder[-1](dvae.features(frames))  # [B, V, h, w]
        tokens = logits.argmax(1).flatten(1)
        return logits, tokens, dvae.decode_tokens(tokens)


def test_features_feed_the_logit_layer():
    dvae, frames = _setup()
    logits = dvae.encoder[-1](dvae.features(frames))
    assert torch.allclose(dvae.encode(frames), logits.log_softmax(1))


@pytest.mark.parametrize("local", [True, False])
def test_split_moves_the_worst_cell_to_an_unused_code_and_draws_the_same_frame(local):
    dvae, frames = _setup(local)
    logits, tokens, before = _state(dvae, frames)
    used = set(tokens.unique().tolist())
    # the worst-drawn cell, as the split finds it
    error = (before - frames).pow(2).mean(1).unfold(1, 4, 4).unfold(2, 4, 4).mean((-1, -2)).flatten()
    worst = int(error.argmax())
    splits = split_dead_codes(dvae, frames, max_splits=1, min_error=0.0)
    assert len(splits) == 1
    source, new = splits[0]
    assert new not in used and source == int(tokens.flatten()[worst])
    logits2, tokens2, after = _state(dvae, frames)
    # the worst cell now has the new code, ahead of its source by at least the margin
    b, n = divmod(worst, tokens.shape[1])
    row, col = divmod(n, 4)
    assert int(tokens2[b, n]) == new
    assert logits2[b, new, row, col] - logits2[b, source, row, col] >= SPLIT_MARGIN - 1e-4
    # cells change only to the new code, and mostly from the source (the fit keeps the other
    # codes' cells where a linear logit can part them; in a random net it cannot always)
    changed = tokens2 != tokens
    assert torch.all(tokens2[changed] == new)
    assert (tokens[changed] == source).float().mean() >= 0.75
    kept = (tokens2 == tokens) | (tokens == source)  # [B, N]: cells drawn by the same weights as before
    if local:  # each cell draws its own patch
        pixels = kept.view(-1, 1, 4, 4).repeat_interleave(4, -1).repeat_interleave(4, -2).expand_as(after)
        assert torch.allclose(after[pixels], before[pixels], atol=1e-6)
    weight = dvae.decoder[0].weight  # [hid, V, k, k]: a one-hot code at new draws what one at source drew
    assert torch.equal(weight[:, new], weight[:, source])
    # the other codes' weights did not move
    others = [v for v in range(32) if v != new]
    assert torch.equal(logits2[:, others], logits[:, others])


def test_split_limits():
    dvae, frames = _setup()
    assert split_dead_codes(dvae, frames, max_splits=0, min_error=0.0) == []
    assert split_dead_codes(dvae, frames, max_splits=4, min_error=1e9) == []  # every cell is drawn well enough
    splits = split_dead_codes(dvae, frames, max_splits=3, min_error=0.0)
    news = [new for _, new in splits]
    assert 1 <= len(splits) <= 3 and len(set(news)) == len(news)
    with pytest.raises(ValueError, match="max_splits"):
        split_dead_codes(dvae, frames, max_splits=-1, min_error=0.0)
