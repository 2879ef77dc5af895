"""Trained world models that travel without their dataset or a pickle.

An exported model is a folder:

- ``model.safetensors``: the weights (``safetensors``; shared tensors stored once);
- ``config.json``: what rebuilds the model: which model (COMPAS or C-SWM), its configuration
  dataclass, the action size and kind, the keys (:func:`describe`);
- ``README.md``: a model card (``recipes/export.py`` writes one from the run's report).

:func:`load_pretrained` reads such a folder, or a run folder of ``recipes/train.py`` (its
checkpoint carries the same description), and :meth:`COMPASWorldModel.from_pretrained` /
:meth:`CSWMWorldModel.from_pretrained` call it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from torchrl.data import OneHot

from torchrl_compas.keys import COMPASKeys
from torchrl_compas.protocol import SlotWorldModel

FORMAT = "torchrl_compas.world_model/1"
"""The version of :func:`describe`'s layout."""
WEIGHTS, CONFIG, CARD = "model.safetensors", "config.json", "README.md"


def describe(world_model: SlotWorldModel) -> dict[str, Any]:
    """What rebuilds ``world_model`` (JSON-serialisable): its kind, configuration, action size and
    kind, and keys.

    Examples:
        >>> from torchrl_compas import COMPASConfig, make_compas_world_model
        >>> d = describe(make_compas_world_model(COMPASConfig.tiny(), OneHot(6)))
        >>> d["model"], d["action_size"], d["discrete"], d["keys"]["pixels"]
        ('compas', 6, True, 'pixels')
    """
    from torchrl_compas.baselines import CSWMWorldModel
    from torchrl_compas.modules import COMPASWorldModel

    if isinstance(world_model, COMPASWorldModel):
        kind = "compas"
    elif isinstance(world_model, CSWMWorldModel):
        kind = "cswm"
    else:
        raise ValueError(f"describe() knows COMPASWorldModel and CSWMWorldModel; got {type(world_model).__name__}.")
    keys = {name: list(k) if isinstance(k, tuple) else k for name, k in vars(world_model.keys).items()}
    return {
        "format": FORMAT,
        "model": kind,
        "model_config": world_model.config.to_dict(),
        "action_size": int(world_model.action_size),
        "discrete": bool(world_model.discrete),
        "keys": keys,
        "has_slot_masks": bool(world_model.has_slot_masks),
    }


def build(description: dict[str, Any]) -> SlotWorldModel:
    """An untrained world model from :func:`describe`'s output (the weights are loaded separately)."""
    from torchrl_compas import COMPASConfig, make_compas_world_model
    from torchrl_compas.baselines import CSWMConfig, make_cswm_world_model

    if description.get("format") != FORMAT:
        raise ValueError(
            f"Unknown world-model description format {description.get('format')!r}; this version reads {FORMAT!r}."
        )
    keys = COMPASKeys(**{name: tuple(k) if isinstance(k, list) else k for name, k in description["keys"].items()})
    size = int(description["action_size"])
    spec = OneHot(size) if description["discrete"] else size
    if description["model"] == "compas":
        return make_compas_world_model(COMPASConfig.from_dict(description["model_config"]), spec, keys=keys)
    if description["model"] == "cswm":
        cfg = CSWMConfig.from_dict(description["model_config"])
        return make_cswm_world_model(cfg, spec, keys=keys, maps=description.get("has_slot_masks", True))
    raise ValueError(f"Unknown model {description['model']!r} (expected 'compas' or 'cswm').")


def _as_built(world_model: SlotWorldModel) -> SlotWorldModel:
    """The model whose state-dict layout :func:`build` reproduces (COMPAS: its config's dynamics)."""
    from torchrl_compas.modules import COMPASWorldModel

    if isinstance(world_model, COMPASWorldModel):
        return world_model.with_dynamics(world_model.config.dynamics.kind)
    return world_model


def save_pretrained(world_model: SlotWorldModel, folder: str | Path, *, card: str | None = None) -> dict[str, Path]:
    """Write ``model.safetensors``, ``config.json`` and (given ``card``) ``README.md`` into
    ``folder``; returns their paths. Loads back with :func:`load_pretrained`, no dataset needed."""
    from safetensors.torch import save_model

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {"weights": folder / WEIGHTS, "config": folder / CONFIG}
    model = _as_built(world_model)
    save_model(model, str(paths["weights"]), metadata={"format": FORMAT})
    paths["config"].write_text(json.dumps(describe(model), indent=2) + "\n")
    if card is not None:
        paths["card"] = folder / CARD
        paths["card"].write_text(card)
    return paths


def from_checkpoint(saved: dict[str, Any], *, source: str = "the checkpoint") -> SlotWorldModel:
    """The trained world model of a loaded ``recipes/train.py`` checkpoint (its ``world_model``
    description and ``model`` weights), in the mode and on the device it is built in."""
    if "world_model" not in saved:
        raise ValueError(
            f"{source} predates checkpoints that describe their model (action size and kind): "
            "load it with torchrl_compas.training.runs.load_run (it reads them from the eval dataset), or "
            "export it with recipes/export.py, which does the same."
        )
    model = build(saved["world_model"])
    model.load_state_dict(saved["model"])
    return model


def load_pretrained(
    path: str | Path, *, device: str | torch.device = "cpu", expect: type | None = None
) -> SlotWorldModel:
    """The trained world model (eval mode) in ``path``: an exported folder (``config.json`` +
    ``model.safetensors``), a run folder of ``recipes/train.py``, or its ``checkpoint.pt``.
    ``expect`` (a world-model class) refuses a model of another kind.

    Exported folders are read without pickle; checkpoints with ``torch.load(weights_only=True)``.
    """
    model = _load(Path(path), device)
    if expect is not None and not isinstance(model, expect):
        raise ValueError(f"{str(path)!r} holds a {type(model).__name__}, not a {expect.__name__}.")
    return model


def _load(path: Path, device: str | torch.device) -> SlotWorldModel:
    if (path / CONFIG).is_file():
        from safetensors.torch import load_model

        description = json.loads((path / CONFIG).read_text())
        if not (path / WEIGHTS).is_file():
            raise FileNotFoundError(f"{str(path)!r} has {CONFIG} but no {WEIGHTS}: export it again.")
        model = build(description)
        load_model(model, str(path / WEIGHTS), strict=True)
        return model.to(device).eval()
    from torchrl_compas.training.checkpoint import LATEST, load_checkpoint

    checkpoint = path / LATEST if path.is_dir() else path
    if not checkpoint.is_file():
        raise FileNotFoundError(
            f"No world model at {str(path)!r}: expected an exported folder ({CONFIG} and {WEIGHTS}), a run "
            f"folder of recipes/train.py or its {LATEST}."
        )
    saved = load_checkpoint(checkpoint, map_location=device)
    return from_checkpoint(saved, source=repr(str(checkpoint))).to(device).eval()
