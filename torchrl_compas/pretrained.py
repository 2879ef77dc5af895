"""Trained world models that travel without their dataset or a pickle: the one module that knows
every model family, through :data:`MODEL_KINDS`.

An exported model is a folder (``model.safetensors``, ``config.json``, ``README.md``; the layout is
:mod:`torchrl_compas.io.saved`'s). :func:`load_pretrained` reads such a folder, or a run folder of
``recipes/train.py`` (its checkpoint carries the same description), whichever model it holds;
:meth:`COMPASWorldModel.from_pretrained` / :meth:`CSWMWorldModel.from_pretrained` read their own
kind only.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import save_model

from torchrl_compas.baselines import CSWMWorldModel
from torchrl_compas.io.files import atomic_output, disk_full_error, write_text
from torchrl_compas.io.saved import CARD, CONFIG, FORMAT, WEIGHTS, check_description, load_saved
from torchrl_compas.io.saved import from_checkpoint as _from_checkpoint
from torchrl_compas.keys import COMPASKeys
from torchrl_compas.modules import COMPASWorldModel
from torchrl_compas.protocol import SlotWorldModel

__all__ = [
    "CARD",
    "CONFIG",
    "FORMAT",
    "MODEL_KINDS",
    "WEIGHTS",
    "build",
    "describe",
    "description",
    "from_checkpoint",
    "load_pretrained",
    "save_pretrained",
]

MODEL_KINDS: dict[str, type[COMPASWorldModel] | type[CSWMWorldModel]] = {
    COMPASWorldModel.kind: COMPASWorldModel,
    CSWMWorldModel.kind: CSWMWorldModel,
}
"""Model kind (``description["model"]``) -> its class, which builds itself from a description
(``from_description``)."""


def describe(world_model: SlotWorldModel) -> dict[str, Any]:
    """What rebuilds ``world_model`` (JSON-serialisable): its kind, configuration, action size and
    kind, and keys.

    Examples:
        >>> from torchrl.data import OneHot
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> d = describe(make_compas_world_model(COMPASConfig.tiny(), OneHot(6)))
        >>> d["model"], d["action_size"], d["discrete"], d["keys"]["pixels"]
        ('compas', 6, True, 'pixels')
    """
    kind = getattr(world_model, "kind", None)
    if kind not in MODEL_KINDS or not isinstance(world_model, MODEL_KINDS[kind]):
        known = " and ".join(c.__name__ for c in MODEL_KINDS.values())
        raise ValueError(f"describe() knows {known}; got {type(world_model).__name__}.")
    return description(
        kind,
        world_model.config.to_dict(),
        world_model.action_size,
        discrete=world_model.discrete,
        keys=world_model.keys,
        has_slot_masks=world_model.has_slot_masks,
    )


def description(
    kind: str,
    model_config: dict[str, Any],
    action_size: int,
    *,
    discrete: bool,
    keys: COMPASKeys | None = None,
    has_slot_masks: bool = True,
) -> dict[str, Any]:
    """The description of a model of ``kind`` (a key of :data:`MODEL_KINDS`) with the
    configuration ``model_config`` (its dataclass as a dict), ``action_size`` actions (one-hot when
    ``discrete``) and ``keys`` (default :class:`~torchrl_compas.keys.COMPASKeys`'s): what
    :func:`build` rebuilds it from."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"Unknown model {kind!r} (expected one of {sorted(MODEL_KINDS)}).")
    keys = COMPASKeys() if keys is None else keys
    return {
        "format": FORMAT,
        "model": kind,
        "model_config": model_config,
        "action_size": int(action_size),
        "discrete": bool(discrete),
        "keys": {name: list(k) if isinstance(k, tuple) else k for name, k in vars(keys).items()},
        "has_slot_masks": bool(has_slot_masks),
    }


def build(description: dict[str, Any]) -> SlotWorldModel:
    """An untrained world model from :func:`describe`'s output (the weights are loaded separately)."""
    check_description(description)
    cls = MODEL_KINDS.get(description["model"])
    if cls is None:
        raise ValueError(f"Unknown model {description['model']!r} (expected one of {sorted(MODEL_KINDS)}).")
    return cls.from_description(description)


def _as_built(world_model: SlotWorldModel) -> SlotWorldModel:
    """The model whose state-dict layout :func:`build` reproduces (COMPAS: its config's dynamics)."""
    if isinstance(world_model, COMPASWorldModel):
        return world_model.with_dynamics(world_model.config.dynamics.kind)
    return world_model


def save_pretrained(world_model: SlotWorldModel, folder: str | Path, *, card: str | None = None) -> dict[str, Path]:
    """Write ``model.safetensors``, ``config.json`` and (given ``card``) ``README.md`` into
    ``folder``; returns their paths. Loads back with :func:`load_pretrained`, no dataset needed."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {"weights": folder / WEIGHTS, "config": folder / CONFIG}
    model = _as_built(world_model)
    need = sum(t.numel() * t.element_size() for t in model.state_dict().values())
    try:
        with atomic_output(paths["weights"], need_bytes=need) as tmp:
            save_model(model, str(tmp), metadata={"format": FORMAT})
    except SafetensorError as err:  # safetensors' own I/O errors (a full disk) are not OSErrors
        raise disk_full_error(paths["weights"], err, need) from err
    write_text(paths["config"], json.dumps(describe(model), indent=2) + "\n")
    if card is not None:
        paths["card"] = write_text(folder / CARD, card)
    return paths


def from_checkpoint(saved: dict[str, Any], *, source: str = "the checkpoint") -> SlotWorldModel:
    """The trained world model of a loaded ``recipes/train.py`` checkpoint (its ``world_model``
    description and ``model`` weights), in the mode and on the device it is built in."""
    return _from_checkpoint(saved, build, source=source)


def load_pretrained(
    path: str | Path, *, device: str | torch.device = "cpu", expect: type | None = None
) -> SlotWorldModel:
    """The trained world model (eval mode) in ``path``: an exported folder (``config.json`` +
    ``model.safetensors``), a run folder of ``recipes/train.py``, or its ``checkpoint.pt``.
    ``expect`` (a world-model class) refuses a model of another kind.

    Exported folders are read without pickle; checkpoints with ``torch.load(weights_only=True)``.
    """
    model = load_saved(path, build, device=device)
    if expect is not None and not isinstance(model, expect):
        raise ValueError(f"{str(path)!r} holds a {type(model).__name__}, not a {expect.__name__}.")
    return model
