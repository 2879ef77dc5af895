from __future__ import annotations

from typing import get_args

import pytest
from omegaconf import OmegaConf

from torchrl_compas.baselines.config import ATTENTIONS, ActionAttention
from torchrl_compas.config import DYNAMICS_KINDS, SLOT_INITS
from torchrl_compas.envs import ENV_NAMES
from torchrl_compas.metrics.evaluate import DISTANCES, Distance
from torchrl_compas.metrics.ranking import Ties
from torchrl_compas.training.config import MODEL_NAMES, OptimConfig, TrainConfig, check_phases, choices, model_config


def test_the_recipe_choices_are_the_library_definitions():
    """One source per choice: the recipe's allowed values are the library's own constants."""
    c = choices()
    assert c["env.name"] == ENV_NAMES and c["model.preset"] == tuple(MODEL_NAMES)
    assert c["model.slot_init"] == SLOT_INITS and c["model.dynamics"] == DYNAMICS_KINDS
    assert c["validation.ties"] == get_args(Ties) and c["validation.distance"] == get_args(Distance)
    assert tuple(DISTANCES) == get_args(Distance)  # every distance rule is described
    assert ATTENTIONS == get_args(ActionAttention)
    assert {p.removeprefix("cswm_") for p in MODEL_NAMES if p.startswith("cswm_")} == set(ATTENTIONS) - {"none"}


def test_model_overrides_reach_the_model_config():
    """The recipe's binding and tokenizer flags land in the COMPASConfig, and unset ones keep the
    preset's values."""
    base = OmegaConf.structured(TrainConfig)
    base.env.name, base.model.preset, base.model.image_size = "pong", "small", 64
    plain = model_config(base)
    assert not plain.tokenizer.local_decoder and not plain.slots.appearance_keys
    assert not plain.transformer.parallel and plain.transformer.input_mask == 0.0
    cfg = base.copy()
    cfg.model.local_decoder, cfg.model.fixed_keys, cfg.model.appearance_keys = True, True, True
    cfg.model.parallel_decoder, cfg.model.input_mask = True, 0.25
    cfg.model.slot_init, cfg.model.key_position = "farthest", 0.0
    changed = model_config(cfg)
    assert changed.tokenizer.local_decoder and changed.tokenizer.image_size == 64
    assert changed.slots.appearance_keys and changed.slots.fixed_keys and changed.slots.init == "farthest"
    assert changed.transformer.parallel and changed.transformer.input_mask == 0.25


def test_a_run_that_ends_in_the_dvae_warm_start_is_refused_unless_asked():
    """The transformer trains only after ``optim.dvae_warmup_steps``: a COMPAS run no longer than
    that is refused (naming both settings), unless ``optim.allow_dvae_only``; C-SWM has no dVAE."""
    optim = OptimConfig(dvae_warmup_steps=800)
    with pytest.raises(ValueError, match=r"the run's 800 steps .*optim.dvae_warmup_steps=800.*allow_dvae_only=true"):
        check_phases(optim, 800)
    check_phases(optim, 801)  # one whole-model step
    check_phases(optim, 20, cswm=True)
    check_phases(OptimConfig(dvae_warmup_steps=800, allow_dvae_only=True), 20)
    check_phases(OptimConfig(dvae_warmup_steps=0), 1)
