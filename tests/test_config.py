from __future__ import annotations

from dataclasses import replace
from typing import get_args, get_type_hints

import pytest

from torchrl_compas import COMPASConfig, TokenizerConfig, TransformerConfig
from torchrl_compas.config import DYNAMICS_KINDS, SLOT_INITS, DynamicsConfig, SlotEncoderConfig


def test_paper_pong_matches_tables():
    cfg = COMPASConfig.paper_pong()
    assert cfg.tokenizer.image_size == 64 and cfg.num_tokens == 256
    assert cfg.tokenizer.vocab_size == 512
    assert (cfg.transformer.layers, cfg.transformer.heads, cfg.transformer.width) == (6, 4, 128)
    assert (cfg.slots.iterations, cfg.slots.slot_dim, cfg.slots.num_slots) == (5, 64, 5)


def test_paper_trifinger_matches_tables():
    cfg = COMPASConfig.paper_trifinger()
    assert cfg.tokenizer.image_size == 96 and cfg.num_tokens == 576
    assert cfg.slots.num_slots == 6
    assert COMPASConfig.paper_trifinger(num_slots=8).slots.num_slots == 8


def test_image_size_not_divisible_by_4():
    with pytest.raises(ValueError, match=r"image_size must be divisible by 4.*got image_size=62"):
        TokenizerConfig(image_size=62)


def test_width_not_divisible_by_heads():
    with pytest.raises(ValueError, match=r"width must be divisible by heads; got width=130, heads=4"):
        TransformerConfig(width=130, heads=4)


def test_non_positive_fields():
    with pytest.raises(ValueError, match=r"SlotEncoderConfig.num_slots must be a positive int; got 0"):
        SlotEncoderConfig(num_slots=0)


def test_dict_round_trip_and_unknown_field():
    cfg = COMPASConfig.tiny()
    assert COMPASConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"Unknown COMPASConfig field\(s\) \['slotz'\]"):
        COMPASConfig.from_dict({"slotz": {}})


def test_fixed_choices_are_literals_checked_at_construction():

    assert get_args(get_type_hints(SlotEncoderConfig)["init"]) == SLOT_INITS == ("gaussian", "learned", "farthest")
    assert get_args(get_type_hints(DynamicsConfig)["kind"]) == DYNAMICS_KINDS == ("tokens", "slots")
    with pytest.raises(
        ValueError, match=r"SlotEncoderConfig.init must be one of \('gaussian', 'learned', 'farthest'\); got 'uniform'"
    ):
        SlotEncoderConfig(init="uniform")


def test_configs_saved_with_the_old_temperature_fields_still_load():
    """The Gumbel schedule left TokenizerConfig (the recipe's optim.tau_* is its only copy)."""
    old = COMPASConfig.tiny().to_dict()
    old["tokenizer"].update(tau_start=1.0, tau_end=0.1, tau_steps=30_000)
    assert COMPASConfig.from_dict(old) == COMPASConfig.tiny()
    assert "tau_start" not in COMPASConfig.tiny().to_dict()["tokenizer"]


def test_farthest_slot_init_refuses_slot_space_dynamics():
    base = COMPASConfig.tiny()
    with pytest.raises(ValueError, match="farthest"):
        replace(base, slots=replace(base.slots, init="farthest"), dynamics=DynamicsConfig(kind="slots"))
