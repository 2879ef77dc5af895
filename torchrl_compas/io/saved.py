"""Saved world models: the description a file carries, and loading one into the model it builds.

A saved model is either an exported folder:

- ``model.safetensors``: the weights (``safetensors``; shared tensors stored once);
- ``config.json``: the model's description: its kind (``"compas"``, ``"cswm"``), its configuration
  dataclass as a dict, the action size and kind, the keys (written by
  :func:`torchrl_compas.pretrained.describe`);
- ``README.md``: a model card (``recipes/export.py`` writes one from the run's report);

or a checkpoint of ``recipes/train.py`` (its ``world_model`` entry is the same description, its
``model`` entry the state dict). This module reads both without pickle and knows no model family:
the caller passes a ``build(description)`` that returns the untrained model
(:meth:`COMPASWorldModel.from_description <torchrl_compas.COMPASWorldModel.from_description>`,
:meth:`CSWMWorldModel.from_description <torchrl_compas.baselines.CSWMWorldModel.from_description>`,
or :func:`torchrl_compas.pretrained.build` for either).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_model
from torch import nn
from torchrl.data import OneHot, TensorSpec

from torchrl_compas.io.checkpoint import LATEST, load_checkpoint
from torchrl_compas.keys import COMPASKeys

FORMAT = "torchrl_compas.world_model/1"
"""The version of the description's layout."""
WEIGHTS, CONFIG, CARD = "model.safetensors", "config.json", "README.md"

Build = Callable[[dict[str, Any]], nn.Module]
"""``build(description) -> model``: the untrained model a description describes."""


_FIELDS = {  # field -> (type check, what it must be)
    "model": (lambda v: isinstance(v, str), "the model kind, a string such as 'compas'"),
    "model_config": (lambda v: isinstance(v, dict), "the configuration dataclass as a JSON object"),
    "action_size": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v > 0, "a positive integer"),
    "discrete": (lambda v: isinstance(v, bool), "true (one-hot actions) or false (continuous)"),
    "keys": (
        lambda v: (
            isinstance(v, dict)
            and all(
                isinstance(k, str) or (isinstance(k, list) and all(isinstance(x, str) for x in k)) for k in v.values()
            )
        ),
        "an object of key names (strings, or lists of strings for nested keys)",
    ),
}


def check_description(description: dict[str, Any], kind: str | None = None, *, source: str = "it") -> None:
    """Refuse a description of an unknown layout, with a missing or mistyped field (named with what
    it must be), or, given ``kind``, of another model kind."""
    if not isinstance(description, dict):
        raise ValueError(f"{source}: a world-model description is a JSON object; got {type(description).__name__}.")
    if description.get("format") != FORMAT:
        raise ValueError(
            f"{source}: unknown world-model description format {description.get('format')!r}; this version reads "
            f"{FORMAT!r}."
        )
    for name, (ok, what) in _FIELDS.items():
        if name not in description:
            raise ValueError(f"{source}: the description has no {name!r} ({what}).")
        if not ok(description[name]):
            raise ValueError(f"{source}: {name!r} must be {what}; got {description[name]!r}.")
    if "has_slot_masks" in description and not isinstance(description["has_slot_masks"], bool):
        raise ValueError(f"{source}: 'has_slot_masks' must be true or false; got {description['has_slot_masks']!r}.")
    if kind is not None and description.get("model") != kind:
        raise ValueError(
            f"{source} holds a {description.get('model')!r} model, not a {kind!r} one: load it with the "
            f"from_pretrained of its own class, or torchrl_compas.pretrained.load_pretrained (any kind)."
        )


def keys_of(description: dict[str, Any]) -> COMPASKeys:
    """The keys a description names (JSON lists back to nested-key tuples)."""
    return COMPASKeys(**{name: tuple(k) if isinstance(k, list) else k for name, k in description["keys"].items()})


def action_spec_of(description: dict[str, Any]) -> TensorSpec | int:
    """The action spec a description names: ``OneHot(A)`` for discrete actions, else the size A."""
    size = int(description["action_size"])
    return OneHot(size) if description["discrete"] else size


def from_checkpoint(saved: dict[str, Any], build: Build, *, source: str = "the checkpoint") -> nn.Module:
    """The trained model of a loaded ``recipes/train.py`` checkpoint (its ``world_model``
    description and ``model`` weights), in the mode and on the device it is built in."""
    if "world_model" not in saved:
        raise ValueError(
            f"{source} predates checkpoints that describe their model (action size and kind): "
            "load it with torchrl_compas.training.runs.load_run (it reads them from the eval dataset), or "
            "export it with recipes/export.py, which does the same."
        )
    check_description(saved["world_model"], source=source)
    check_finite(saved["model"], source=source)
    probe = _on_meta(build, saved["world_model"], source=source)
    if probe is not None:  # shapes and dtypes before any allocation
        check_state(saved["model"], probe, source=source)
    model = _build(build, saved["world_model"], source=source)
    check_state(saved["model"], model, source=source)
    model.load_state_dict(saved["model"])
    return model


def _build(build: Build, description: dict[str, Any], *, source: str) -> nn.Module:
    """``build(description)``, with a bad ``model_config`` field named with the file it came from."""
    try:
        return build(description)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: its description's 'model_config' does not build a model: {err}") from err


def _check_tensors(found, model: nn.Module, *, source: str, described: str, mismatch: str) -> None:
    """Refuse the first of ``found`` (``(name, dtype, shape)`` triples) whose dtype or shape differs
    from ``model``'s state dict (``load_state_dict`` would cast an int32 tensor into float weights
    without a word). ``described`` says where the model comes from, ``mismatch`` what to do."""
    expected = model.state_dict()
    for name, dtype, shape in found:
        want = expected.get(name)
        if want is None:
            continue  # strict loading names unexpected or missing tensors
        if dtype != want.dtype or list(shape) != list(want.shape):
            raise ValueError(
                f"{source}: tensor {name!r} is {dtype} {list(shape)}, but the model {described} has {want.dtype} "
                f"{list(want.shape)}: {mismatch}"
            )


def check_state(state: dict[str, Any], model: nn.Module, *, source: str) -> None:
    """Refuse a state dict whose tensors differ from ``model``'s in dtype or shape."""
    found = [(name, t.dtype, t.shape) for name, t in state.items() if torch.is_tensor(t)]
    _check_tensors(found, model, source=source, described="its description builds",
                   mismatch="the weights and the description do not belong together.")  # fmt: skip


def check_weights_file(path: Path, model: nn.Module) -> None:
    """Refuse a ``model.safetensors`` whose tensors differ from ``model``'s state dict in dtype or
    shape, read from the file's header before any weight is loaded."""
    with safe_open(str(path), "pt") as f:
        pieces = {name: f.get_slice(name) for name in f.keys()}
        found = [
            (name, _SAFETENSORS_DTYPES.get(p.get_dtype(), p.get_dtype()), p.get_shape()) for name, p in pieces.items()
        ]
    _check_tensors(found, model, source=repr(str(path)), described=f"its {CONFIG} describes",
                   mismatch="the weights and the config do not belong together. Export the model again.")  # fmt: skip


_SAFETENSORS_DTYPES = {
    "F64": torch.float64, "F32": torch.float32, "F16": torch.float16, "BF16": torch.bfloat16,
    "I64": torch.int64, "I32": torch.int32, "I16": torch.int16, "I8": torch.int8, "U8": torch.uint8,
    "BOOL": torch.bool,
}  # fmt: skip


def check_finite(state: dict[str, torch.Tensor], *, source: str) -> None:
    """Refuse weights with NaN or inf values, naming the first tensors that hold them."""
    bad, seen = [], set()
    for k, v in state.items():
        if torch.is_tensor(v) and v.is_floating_point() and v.data_ptr() not in seen:  # shared tensors once
            seen.add(v.data_ptr())
            if not torch.isfinite(v).all():
                bad.append(k)
    if bad:
        raise ValueError(
            f"{source} holds non-finite weights in {len(bad)} tensors ({', '.join(bad[:4])}"
            f"{' ...' if len(bad) > 4 else ''}): a diverged or damaged model is not loaded."
        )


def _on_meta(build: Build, description: dict[str, Any], *, source: str) -> nn.Module | None:
    """The model ``description`` builds, on the meta device (shapes and dtypes, no storage), or None
    for a family whose construction computes on its tensors (C-SWM's encoder runs ``nonzero``)."""
    try:
        with torch.device("meta"):
            return _build(build, description, source=source)
    except (NotImplementedError, RuntimeError):
        return None


def load_saved(path: str | Path, build: Build, *, device: str | torch.device = "cpu") -> nn.Module:
    """The trained model (eval mode, on ``device``) in ``path``: an exported folder
    (``config.json`` + ``model.safetensors``), a run folder of ``recipes/train.py``, or its
    ``checkpoint.pt``. Exported folders are read without pickle; checkpoints with
    ``torch.load(weights_only=True)``."""
    path = Path(path)
    if (path / CONFIG).is_file() and not (path / LATEST).is_file():  # a run folder: its own checkpoint
        source = repr(str(path / CONFIG))
        try:
            description = json.loads((path / CONFIG).read_text())
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as err:
            raise ValueError(f"{source} is not valid JSON ({err}): export the model again.") from None
        if not (path / WEIGHTS).is_file():
            raise FileNotFoundError(f"{str(path)!r} has {CONFIG} but no {WEIGHTS}: export it again.")
        check_description(description, source=source)
        probe = _on_meta(build, description, source=source)  # shapes without memory: a 1 kB edit cannot allocate GBs
        if probe is not None:
            check_weights_file(path / WEIGHTS, probe)
        model = _build(build, description, source=source)
        check_weights_file(path / WEIGHTS, model)
        load_model(model, str(path / WEIGHTS), strict=True)
        check_finite(model.state_dict(), source=repr(str(path / WEIGHTS)))
        return model.to(device).eval()
    checkpoint = path / LATEST if path.is_dir() else path
    if not checkpoint.is_file():
        raise FileNotFoundError(
            f"No world model at {str(path)!r}: expected an exported folder ({CONFIG} and {WEIGHTS}), a run "
            f"folder of recipes/train.py or its {LATEST}."
        )
    saved = load_checkpoint(checkpoint, map_location=device)
    return from_checkpoint(saved, build, source=repr(str(checkpoint))).to(device).eval()
