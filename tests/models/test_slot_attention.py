from __future__ import annotations

import pytest
import torch

from torchrl_compas.config import APPEARANCE_MOMENTUM, APPEARANCE_SCALE, SlotEncoderConfig
from torchrl_compas.models import SlotAttention, SlotEncoder
from torchrl_compas.models.slot_attention import farthest_points


def test_shapes_and_attention_normalised_over_slots():
    sa = SlotAttention(input_dim=8, slot_dim=16, num_slots=4, iterations=3, mlp_hidden=32)
    slots, attn = sa(torch.randn(2, 10, 8))
    assert slots.shape == (2, 4, 16) and attn.shape == (2, 4, 10)
    assert torch.allclose(attn.sum(1), torch.ones(2, 10), atol=1e-5)


def test_deterministic_under_a_seed():
    sa = SlotAttention(8, 16, 4, iterations=3)
    x = torch.randn(2, 10, 8)
    a, _ = sa(x, generator=torch.Generator().manual_seed(3))
    b, _ = sa(x, generator=torch.Generator().manual_seed(3))
    c, _ = sa(x, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_invariant_to_input_permutation():
    sa = SlotAttention(8, 16, 4, iterations=3)
    x = torch.randn(2, 10, 8)
    perm = torch.randperm(10)
    a, attn_a = sa(x, generator=torch.Generator().manual_seed(0))
    b, attn_b = sa(x[:, perm], generator=torch.Generator().manual_seed(0))
    assert torch.allclose(a, b, atol=1e-5)
    assert torch.allclose(attn_a[:, :, perm], attn_b, atol=1e-5)


def test_equivariant_to_initial_slot_permutation():
    sa = SlotAttention(8, 16, 4, iterations=3)
    x = torch.randn(2, 10, 8)
    init = torch.randn(2, 4, 16)
    perm = torch.tensor([2, 0, 3, 1])
    a, _ = sa(x, slots=init)
    b, _ = sa(x, slots=init[:, perm])
    assert torch.allclose(a[:, perm], b, atol=1e-5)


def test_gradient_reaches_every_parameter_including_the_initialisation():
    sa = SlotAttention(8, 16, 4, iterations=3)
    slots, _ = sa(torch.randn(2, 10, 8))
    slots.pow(2).sum().backward()
    for name, p in sa.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_only_last_iteration_has_a_graph():
    """Gradient through the last iteration only: d slots / d inputs equals that of one iteration
    started from the (detached) result of the first iterations."""
    torch.manual_seed(0)
    sa = SlotAttention(8, 16, 4, iterations=3)
    x = torch.randn(1, 10, 8, requires_grad=True)
    init = torch.randn(1, 4, 16)
    out, _ = sa(x, slots=init)
    (g_full,) = torch.autograd.grad(out.sum(), x)
    inputs = sa.norm_inputs(x)
    k, v = sa.to_k(inputs), sa.to_v(inputs)
    with torch.no_grad():
        s = init
        for _ in range(2):
            s, _ = sa.step(s, k, v)
    ref, _ = sa.step(s, k, v)
    (g_ref,) = torch.autograd.grad(ref.sum(), x)
    assert torch.allclose(out, ref, atol=1e-6)
    assert torch.allclose(g_full, g_ref, atol=1e-6)


def test_slot_encoder_shapes():
    enc = SlotEncoder(SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=16, iterations=2), 32, 16)
    slots, attn = enc(torch.randint(0, 32, (5, 16)))
    assert slots.shape == (5, 3, 16) and attn.shape == (5, 3, 16)


def test_int_seed_equals_generator():
    sa = SlotAttention(8, 16, 4, iterations=2)
    x = torch.randn(2, 10, 8)
    a, _ = sa(x, generator=11)
    b, _ = sa(x, generator=torch.Generator().manual_seed(11))
    assert torch.equal(a, b)


def test_learned_init_is_deterministic_and_trained():
    sa = SlotAttention(8, 16, 4, iterations=2, init="learned")
    x = torch.randn(2, 10, 8)
    a, _ = sa(x)
    b, _ = sa(x)
    assert torch.equal(a, b)
    a.sum().backward()
    assert sa.slots_init.grad.abs().sum() > 0


def test_position_embedding_at_token_scale():
    torch.manual_seed(0)
    enc = SlotEncoder(SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=64), 32, 256)
    pos, tok = enc.position_embedding.std().item(), enc.token_embedding.weight.std().item()
    assert 0.8 < pos / tok < 1.2  # positions as large as tokens: slots can carry where an object is
    gpt2 = SlotEncoder(SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=64, position_std=0.02), 32, 256)
    assert gpt2.position_embedding.std().item() < 0.03
    with pytest.raises(ValueError, match="position_std"):
        SlotEncoderConfig(position_std=-1.0)


def test_keys_without_positions_group_tokens_by_what_they_are():
    """key_position=0: identical tokens get identical keys wherever they are, so their masks over
    the slots are the same; with the default, the positions make them differ."""
    torch.manual_seed(0)
    tokens = torch.zeros(1, 16, dtype=torch.long)
    tokens[0, 5] = 3  # one object token among fifteen background tokens
    for key_position, same in ((0.0, True), (1.0, False)):
        cfg = SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=16, mlp_hidden=32, key_position=key_position)
        enc = SlotEncoder(cfg, vocab_size=8, num_tokens=16)
        slots, attn = enc(tokens, generator=0)
        background = attn[0][:, tokens[0] == 0]  # [K, 15]
        assert torch.allclose(background, background[:, :1].expand_as(background), atol=1e-5) == same
        # the values still see the positions: moving the object changes the slots
        moved = tokens.roll(3, dims=1)
        assert not torch.allclose(enc(moved, generator=0)[0], slots)


def test_key_position_is_checked():
    with pytest.raises(ValueError, match="key_position"):
        SlotEncoderConfig(key_position=1.5)


def test_fixed_keys_are_buffers_that_no_gradient_reaches():
    torch.manual_seed(0)
    cfg = SlotEncoderConfig(num_slots=3, slot_dim=16, embed_dim=16, mlp_hidden=32, key_position=0.0, fixed_keys=True)
    enc = SlotEncoder(cfg, vocab_size=8, num_tokens=16)
    assert {"key_codes", "key_position_codes"} <= set(dict(enc.named_buffers()))
    assert not any("key_codes" in n for n, _ in enc.named_parameters())
    tokens = torch.zeros(2, 16, dtype=torch.long)
    tokens[:, 3], tokens[1, 9] = 5, 5
    slots, attn = enc(tokens, generator=0)
    slots.sum().backward()
    assert enc.slot_attention.to_k.weight.grad is None  # the learned key projection is not used
    # same token, same key: every background token's mask over the slots is the same
    assert torch.allclose(attn[0][:, tokens[0] == 0], attn[0][:, :1].expand(-1, 15), atol=1e-5)


def test_detached_attention_changes_no_value_and_no_gradient_reaches_queries_or_keys():
    torch.manual_seed(0)
    x, init = torch.randn(2, 10, 8), torch.randn(2, 4, 16)
    sa = SlotAttention(8, 16, 4, iterations=3)
    detached = SlotAttention(8, 16, 4, iterations=3, attention_grad=False)
    detached.load_state_dict(sa.state_dict())
    a, attn_a = sa(x, slots=init)
    b, attn_b = detached(x, slots=init)
    assert torch.equal(a, b) and torch.equal(attn_a, attn_b)  # the same forward pass
    b.pow(2).sum().backward()
    # which inputs a slot takes gets no gradient: queries and keys stay as they are
    assert detached.to_q.weight.grad is None and detached.to_k.weight.grad is None
    assert detached.to_v.weight.grad.abs().sum() > 0 and detached.gru.weight_ih.grad.abs().sum() > 0


def test_farthest_points_picks_every_distinct_point_then_the_most_common():
    torch.manual_seed(0)
    codes = torch.randn(6, 16)  # six kinds of point: kind 0 is the common one
    kinds = torch.tensor([0] * 19 + [1, 2, 3, 4, 5] + [0])
    picks = farthest_points(codes[kinds].unsqueeze(0), 8)[0]
    assert set(kinds[picks[:6]].tolist()) == {0, 1, 2, 3, 4, 5}  # each kind once
    assert kinds[picks[6:]].tolist() == [0, 0]  # the spares repeat the most common kind


def _scene(batch: int = 4, n: int = 25) -> torch.Tensor:
    """Background token 0 and five object tokens 1-5 at random places, ``[B, N]``."""
    g = torch.Generator().manual_seed(1)
    tokens = torch.zeros(batch, n, dtype=torch.long)
    for b in range(batch):
        tokens[b, torch.randperm(n, generator=g)[:5]] = torch.arange(1, 6)
    return tokens


def test_farthest_init_with_fixed_keys_gives_every_object_a_slot_of_its_own():
    """Known answer: fixed keys, no positions in the keys, K = 8 for six kinds of token: each
    object token is the only token of its argmax slot, the background has the three others, and
    no learned weight changes which tokens a slot takes."""
    cfg = SlotEncoderConfig(
        num_slots=8, slot_dim=32, embed_dim=32, mlp_hidden=32, iterations=3,
        init="farthest", fixed_keys=True, key_position=0.0,
    )  # fmt: skip
    torch.manual_seed(0)
    enc = SlotEncoder(cfg, vocab_size=16, num_tokens=25)
    tokens = _scene()
    _, attn = enc(tokens)
    owner = attn.argmax(1)  # [B, N]
    for b in range(tokens.shape[0]):
        for obj in range(1, 6):
            (at,) = (tokens[b] == obj).nonzero()[0]
            assert (owner[b] == owner[b, at]).sum() == 1, (b, obj)
        assert len(set(owner[b][tokens[b] == 0].tolist())) == 1  # argmax: one background slot
    with torch.no_grad():
        for p in enc.parameters():
            p.add_(torch.randn_like(p))
    _, attn_after = enc(tokens)
    assert torch.allclose(attn, attn_after, atol=1e-5)


def test_farthest_init_is_deterministic_input_permutation_invariant_and_trains_the_values():
    sa = SlotAttention(8, 16, 4, iterations=3, init="farthest")
    x = torch.randn(2, 10, 8)
    a, attn = sa(x, generator=1)
    b, _ = sa(x, generator=2)  # no random draw: the generator does not matter
    assert torch.equal(a, b)
    perm = torch.randperm(10)
    c, attn_c = sa(x[:, perm])
    assert torch.allclose(a, c, atol=1e-5) and torch.allclose(attn[:, :, perm], attn_c, atol=1e-5)
    a.pow(2).sum().backward()
    for name in ("to_k.weight", "to_v.weight", "gru.weight_ih", "mlp.0.weight"):
        assert sa.get_parameter(name).grad.abs().sum() > 0, name


def test_farthest_init_refuses_what_it_cannot_do():
    sa = SlotAttention(8, 16, 4, iterations=2, init="farthest")
    with pytest.raises(ValueError, match="initial slots"):
        sa(torch.randn(2, 10, 8), slots=torch.randn(2, 4, 16))
    with pytest.raises(ValueError, match="at most 3 slots"):
        sa(torch.randn(2, 3, 8))
    with pytest.raises(ValueError, match="no initial slots"):
        sa.initial_slots(2)


def _appearance_encoder(
    num_slots: int, key_position: float = 0.0, vocab: int = 4, n: int = 16, hue: bool = False
) -> SlotEncoder:
    cfg = SlotEncoderConfig(
        num_slots=num_slots, slot_dim=16, embed_dim=16, mlp_hidden=16, iterations=3,
        init="farthest", fixed_keys=True, appearance_keys=True, key_position=key_position, appearance_hue=hue,
    )  # fmt: skip
    torch.manual_seed(0)
    return SlotEncoder(cfg, vocab_size=vocab, num_tokens=n, patch_dim=3 * 2 * 2)


def _show(enc: SlotEncoder, *colours: tuple[float, float, float]) -> None:
    """Let the encoder see each token id once, as one flat-coloured 2x2 patch."""
    patches = torch.tensor(colours).view(-1, 3, 1).expand(-1, 3, 4).reshape(1, len(colours), 12)
    enc.observe(torch.arange(len(colours)).unsqueeze(0), patches)


def test_appearance_keys_put_look_alike_tokens_in_one_slot():
    """Known answer: four token ids, two dark (the background, drawn two ways) and two yellow
    (an object's inside and its edge). With K = 2, random codes would pair ids at random;
    appearance keys give the object's two ids one slot and the background's two the other."""
    enc = _appearance_encoder(num_slots=2)
    _show(enc, (0.0, 0.0, 0.0), (0.1, 0.1, 0.1), (1.0, 1.0, 0.0), (0.8, 0.8, 0.1))
    tokens = torch.tensor([[0, 1, 0, 1, 0, 2, 3, 0, 1, 3, 2, 0, 0, 1, 0, 1]])
    _, attn = enc(tokens)
    owner = attn.argmax(1)[0]
    obj = tokens[0] >= 2
    assert len(set(owner[obj].tolist())) == 1 and len(set(owner[~obj].tolist())) == 1
    assert owner[obj][0] != owner[~obj][0]
    assert attn[0, :, obj].max(0).values.min() > 0.99  # hard: the yellow ids are far from the dark ones


def test_appearance_keys_with_positions_split_look_alike_objects_that_lie_apart():
    """Two yellow objects in opposite corners of a 4x4 grid: with key_position 0 they look the
    same and share a slot; with key_position 1 each has a slot of its own."""
    tokens = torch.zeros(1, 16, dtype=torch.long)
    tokens[0, [0, 1, 4]] = 2  # top-left
    tokens[0, [11, 14, 15]] = 2  # bottom-right
    owners = {}
    for w in (0.0, 1.0):
        enc = _appearance_encoder(num_slots=3, key_position=w)
        _show(enc, (0.0, 0.0, 0.0), (0.1, 0.1, 0.1), (1.0, 1.0, 0.0), (0.8, 0.8, 0.1))
        owners[w] = enc(tokens)[1].argmax(1)[0]
    assert owners[0.0][0] == owners[0.0][15]
    a, b = owners[1.0][[0, 1, 4]], owners[1.0][[11, 14, 15]]
    assert len(set(a.tolist())) == 1 and len(set(b.tolist())) == 1 and a[0] != b[0]
    assert not set(owners[1.0][tokens[0] == 0].tolist()) & {int(a[0]), int(b[0])}


def test_hue_keys_group_by_colour_where_plain_keys_group_by_brightness():
    """Known answer: a background in a dark and a light grey, a red object lit and in shadow.
    K = 2: plain appearance keys part light from dark; hue keys part the red
    object from the grey background."""
    tokens = torch.tensor([[0, 0, 1, 1, 0, 2, 3, 1, 0, 1, 0, 1, 0, 1, 0, 1]])
    red = tokens[0] >= 2
    parts = {}
    for hue in (False, True):
        enc = _appearance_encoder(num_slots=2, hue=hue)
        _show(enc, (0.05, 0.05, 0.05), (0.7, 0.7, 0.7), (0.9, 0.3, 0.3), (0.3, 0.05, 0.05))
        owner = enc(tokens)[1].argmax(1)[0]
        parts[hue] = len(set(owner[red].tolist())) == 1 and not set(owner[red].tolist()) & set(owner[~red].tolist())
    assert parts == {False: False, True: True}
    with pytest.raises(ValueError, match="appearance_keys=True"):
        SlotEncoderConfig(init="farthest", fixed_keys=True, appearance_hue=True)


def test_appearance_keys_refuse_bad_settings():
    with pytest.raises(ValueError, match="fixed_keys=True and init='farthest'"):
        SlotEncoderConfig(appearance_keys=True, fixed_keys=True, init="gaussian")
    with pytest.raises(ValueError, match="fixed_keys=True"):
        SlotEncoderConfig(appearance_keys=True, init="farthest")
    cfg = SlotEncoderConfig(num_slots=2, init="farthest", fixed_keys=True, appearance_keys=True)
    with pytest.raises(ValueError, match="patch_dim"):
        SlotEncoder(cfg, vocab_size=4, num_tokens=16)
    enc = _appearance_encoder(num_slots=2)
    with pytest.raises(ValueError, match=r"\[B, N, 12\]"):
        enc.observe(torch.zeros(1, 16, dtype=torch.long), torch.rand(1, 16, 48))
    plain = SlotEncoder(SlotEncoderConfig(num_slots=2, slot_dim=16, embed_dim=16), 4, 16)
    with pytest.raises(ValueError, match="appearance_keys=True"):
        plain.observe(torch.zeros(1, 16, dtype=torch.long), torch.rand(1, 16, 12))


def test_appearance_keys_are_running_means_of_each_tokens_patches():
    """Known answer: a token's first batch sets its key to the mean of its patches; later
    batches move it by the momentum; unseen tokens keep theirs."""
    enc = _appearance_encoder(num_slots=2)
    tokens = torch.tensor([[1, 1, 2] + [0] * 13])
    patches = torch.zeros(1, 16, 12)
    patches[0, 0], patches[0, 1], patches[0, 2] = 0.2, 0.6, 1.0
    enc.observe(tokens, patches)
    assert torch.allclose(enc.key_codes[1], torch.full((12,), 0.4)) and torch.allclose(enc.key_codes[2], torch.ones(12))
    assert enc.key_seen.tolist() == [True, True, True, False]
    enc.observe(torch.tensor([[1] * 16]), torch.zeros(1, 16, 12))
    assert torch.allclose(enc.key_codes[1], torch.full((12,), 0.4 * (1 - APPEARANCE_MOMENTUM)))
    assert torch.allclose(enc.key_codes[2], torch.ones(12))
    keys = enc.keys(torch.tensor([[2] * 16]))
    assert keys.shape == (1, 16, 12) and torch.allclose(keys, torch.full_like(keys, APPEARANCE_SCALE))
