from __future__ import annotations

import json
import re

import pytest
import torch
from safetensors.torch import load_file, save_file
from tensordict import TensorDict
from torchrl.data import Bounded, OneHot

from torchrl_compas import COMPASConfig, COMPASKeys, COMPASWorldModel, make_compas_world_model
from torchrl_compas.baselines import CSWMConfig, CSWMWorldModel, make_cswm_world_model
from torchrl_compas.config import DynamicsConfig
from torchrl_compas.io.checkpoint import save_checkpoint
from torchrl_compas.pretrained import describe, load_pretrained, save_pretrained


def _perturbed(wm):
    torch.manual_seed(1)
    with torch.no_grad():
        for p in wm.parameters():
            p.add_(torch.randn_like(p) * 0.05)  # not the init: a round trip must carry the weights
    return wm.eval()


def _same_state(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert sa[k].dtype == sb[k].dtype and torch.equal(sa[k], sb[k]), k


def test_an_export_round_trips_bit_for_bit(tmp_path):
    cfg = COMPASConfig.tiny()
    cfg.dynamics = DynamicsConfig(kind="slots", layers=1, heads=2, width=16)
    keys = COMPASKeys(pixels=("obs", "rgb"), tokens="z")
    wm = _perturbed(make_compas_world_model(cfg, Bounded(-1.0, 1.0, shape=(9,)), keys=keys))
    paths = save_pretrained(wm.with_dynamics("tokens"), tmp_path / "m", card="# card\n")  # a sibling exports too
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["README.md", "config.json", "model.safetensors"]
    assert json.loads(paths["config"].read_text())["keys"]["pixels"] == ["obs", "rgb"]
    back = COMPASWorldModel.from_pretrained(tmp_path / "m")
    _same_state(wm, back)
    assert back.keys == keys and back.action_size == 9 and not back.discrete and back.dynamics == "slots"
    px = torch.randint(0, 256, (2, 3, 16, 16), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    a, b = (m.encode_pixels(px, generator=0) for m in (wm, back))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    with pytest.raises(ValueError, match="holds a 'compas' model, not a 'cswm' one"):
        CSWMWorldModel.from_pretrained(tmp_path / "m")


def test_cswm_exports_and_loads_from_a_run_folder_without_data(tmp_path):
    wm = _perturbed(make_cswm_world_model(CSWMConfig.tiny(), OneHot(20)))
    save_pretrained(wm, tmp_path / "m")
    _same_state(wm, CSWMWorldModel.from_pretrained(tmp_path / "m"))
    # a run folder: its checkpoint describes the model, so no dataset is needed
    save_checkpoint(tmp_path / "run" / "checkpoint.pt", {"model": wm.state_dict(), "world_model": describe(wm)})
    run = load_pretrained(tmp_path / "run")
    _same_state(wm, run)
    td = TensorDict(slots=torch.randn(3, 5, 2), action=torch.eye(20)[:3], batch_size=[3])
    assert torch.equal(wm.step(td["slots"], td["action"])["slots"], run.step(td["slots"], td["action"])["slots"])


def test_what_cannot_be_loaded_says_why(tmp_path):
    with pytest.raises(FileNotFoundError, match="expected an exported folder"):
        load_pretrained(tmp_path)
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    save_checkpoint(tmp_path / "old" / "checkpoint.pt", {"model": wm.state_dict()})
    with pytest.raises(ValueError, match="predates checkpoints that describe their model.*load_run"):
        load_pretrained(tmp_path / "old")


def test_an_export_that_does_not_hold_together_is_refused_naming_the_file_and_the_field(tmp_path):
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    save_pretrained(wm, tmp_path / "m")
    config = tmp_path / "m" / "config.json"
    good = json.loads(config.read_text())
    for field, value, message in (
        ("action_size", 20.7, r"'action_size' must be a positive integer; got 20.7"),
        ("discrete", "no", r"'discrete' must be true \(one-hot actions\) or false"),
        ("keys", {"pixels": {"a": 1}}, r"'keys' must be an object of key names"),
        ("has_slot_masks", "yes", r"'has_slot_masks' must be true or false; got 'yes'"),
        (
            "model_config",
            {**good["model_config"], "bogus": 1},
            r"its description's 'model_config' does not build .*bogus",
        ),
    ):
        config.write_text(json.dumps({**good, field: value}))
        with pytest.raises(ValueError, match=r"config\.json'?: " + message):
            load_pretrained(tmp_path / "m")
    config.write_text(json.dumps({k: v for k, v in good.items() if k != "model_config"}))
    with pytest.raises(ValueError, match=r"config\.json'?: the description has no 'model_config'"):
        load_pretrained(tmp_path / "m")
    config.write_text("{")
    with pytest.raises(ValueError, match=r"config\.json'? is not valid JSON"):
        load_pretrained(tmp_path / "m")
    config.write_text(json.dumps(good))
    # weights of another dtype are refused from the header, NaN weights after loading
    weights = tmp_path / "m" / "model.safetensors"
    state = load_file(weights)
    name = next(k for k, v in state.items() if v.is_floating_point())
    save_file({**state, name: state[name].to(torch.int32)}, weights)
    with pytest.raises(ValueError, match=rf"tensor '{re.escape(name)}' is torch.int32 .* has torch.float32"):
        load_pretrained(tmp_path / "m")
    save_file({**state, name: torch.full_like(state[name], float("nan"))}, weights)
    with pytest.raises(ValueError, match=r"non-finite weights in 1 tensors \(\S*encoder"):  # a shared tensor, once
        load_pretrained(tmp_path / "m")


def test_a_config_edited_to_huge_sizes_is_refused_before_anything_is_allocated(tmp_path):
    """The shapes a config.json describes are checked against the weights' header on the meta
    device first: a vocabulary of 10**9 (64 GB of embeddings) is refused, not allocated."""
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    save_pretrained(wm, tmp_path / "m")
    config = json.loads((tmp_path / "m" / "config.json").read_text())
    config["model_config"]["tokenizer"]["vocab_size"] = 10**9
    (tmp_path / "m" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"\[1000000000, 16\]: the weights and the config do not belong together"):
        load_pretrained(tmp_path / "m")


def test_a_cswm_config_edited_to_huge_sizes_is_refused_too(tmp_path):
    cswm = make_cswm_world_model(CSWMConfig.tiny(), OneHot(20))
    save_pretrained(cswm, tmp_path / "c")
    config = json.loads((tmp_path / "c" / "config.json").read_text())
    config["model_config"]["hidden_dim"] = 10**7
    (tmp_path / "c" / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=r"the weights and the config do not belong together"):
        load_pretrained(tmp_path / "c")


def test_a_folder_with_a_checkpoint_loads_the_checkpoint_even_beside_an_export(tmp_path):
    """load_pretrained on a run folder is the run's latest checkpoint, whatever else lies there."""
    run = tmp_path / "run"
    old = _perturbed(make_compas_world_model(COMPASConfig.tiny(), OneHot(6)))
    save_pretrained(old, run)  # a stale export planted in the run folder
    torch.manual_seed(5)
    new = make_compas_world_model(COMPASConfig.tiny(), OneHot(6)).eval()
    save_checkpoint(run / "checkpoint.pt", {"model": new.state_dict(), "world_model": describe(new), "step": 9})
    _same_state(load_pretrained(run), new)


def test_a_checkpoint_whose_tensors_disagree_with_its_description_is_refused_before_loading(tmp_path):
    """``load_state_dict`` casts: an int32 tensor would truncate float weights, an edited size would
    allocate first. Both are named from the checkpoint, before the model is built."""
    wm = make_compas_world_model(COMPASConfig.tiny(), OneHot(6))
    state = wm.state_dict()
    name = next(k for k, v in state.items() if v.is_floating_point())
    save_checkpoint(tmp_path / "r" / "checkpoint.pt", {"model": {**state, name: state[name].to(torch.int32)},
                                                       "world_model": describe(wm)})  # fmt: skip
    with pytest.raises(ValueError, match=rf"checkpoint\.pt'?: tensor '{re.escape(name)}' is torch.int32"):
        load_pretrained(tmp_path / "r")
    huge = describe(wm)
    huge["model_config"]["tokenizer"]["vocab_size"] = 10**9
    save_checkpoint(tmp_path / "h" / "checkpoint.pt", {"model": state, "world_model": huge})
    with pytest.raises(ValueError, match=r"\[1000000001, 32\]: the weights and the description do not belong"):
        load_pretrained(tmp_path / "h")
