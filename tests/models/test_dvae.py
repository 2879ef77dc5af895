from __future__ import annotations

import torch

from torchrl_compas import TokenizerConfig
from torchrl_compas.models import DVAE


def _dvae():
    return DVAE(TokenizerConfig(image_size=16, vocab_size=32, hidden=16))


def test_shapes_and_token_order():
    dvae = _dvae()
    x = torch.rand(2, 3, 16, 16)
    log_probs = dvae.encode(x)
    assert log_probs.shape == (2, 32, 4, 4)
    assert torch.allclose(log_probs.exp().sum(1), torch.ones(2, 4, 4), atol=1e-5)
    tokens = dvae.tokens_from_log_probs(log_probs)
    assert tokens.shape == (2, 16) and tokens.dtype == torch.int64
    # row-major over the 4x4 grid
    assert torch.equal(tokens.view(2, 4, 4), log_probs.argmax(1))
    # one-hot codes of the tokens put a 1 at the token index of each grid cell
    codes = dvae.codes_from_tokens(tokens)
    assert torch.equal(codes.argmax(1).flatten(1), tokens)
    assert torch.equal(codes.sum(1), torch.ones(2, 4, 4))


def test_relaxed_codes_are_distributions_with_gradient():
    dvae = _dvae()
    log_probs = dvae.encode(torch.rand(2, 3, 16, 16))
    z = dvae.relaxed_codes(log_probs, tau=0.5)
    assert torch.allclose(z.sum(1), torch.ones(2, 4, 4), atol=1e-5)
    recon = dvae.decode(z)
    assert recon.shape == (2, 3, 16, 16)
    recon.sum().backward()
    assert dvae.encoder[0].weight.grad.abs().sum() > 0


def test_low_temperature_approaches_hard_codes():
    dvae = _dvae()
    log_probs = torch.log_softmax(torch.randn(2, 32, 4, 4) * 10, 1)
    z = dvae.relaxed_codes(log_probs, tau=1e-3)
    assert z.max(1).values.min() > 0.9


def test_decode_tokens_clamped():
    dvae = _dvae()
    out = dvae.decode_tokens(torch.randint(0, 32, (3, 16)))
    assert out.shape == (3, 3, 16, 16) and out.min() >= 0 and out.max() <= 1


def test_local_decoder_draws_each_token_on_its_own_patch():
    """Changing one token of a 4x4 grid changes only its 4x4 patch with the local decoder, and
    its neighbours' patches too with Table 6's 3x3 kernels."""
    torch.manual_seed(0)
    changed = {}
    for local in (True, False):
        dvae = DVAE(TokenizerConfig(image_size=16, vocab_size=32, hidden=16, local_decoder=local))
        tokens = torch.zeros(1, 16, dtype=torch.long)
        other = tokens.clone()
        other[0, 5] = 7  # grid cell (1, 1): pixels 4:8, 4:8
        diff = (dvae.decode_tokens(tokens) - dvae.decode_tokens(other)).abs().sum(1)[0] > 1e-6  # [16, 16]
        changed[local] = diff
    outside = changed[True].clone()
    outside[4:8, 4:8] = False
    assert changed[True][4:8, 4:8].any() and not outside.any()
    assert changed[False][:4].any() or changed[False][8:].any() or changed[False][:, :4].any()
