"""Reading trained run folders back (recipes/evaluate.py, recipes/compare.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl_compas.training.checkpoint import LATEST, load_checkpoint
from torchrl_compas.training.config import MODEL_NAMES, dataset_path, is_cswm


def load_run(run_dir: str | Path, device: str = "cpu", data_root: str | None = None) -> tuple[Any, Any, dict]:
    """``(world_model, eval dataset, config)`` of a run folder written by recipes/train.py.

    The checkpoint is read with ``torch.load(weights_only=True)``; the model (COMPAS or a C-SWM
    baseline) is rebuilt from its saved configuration. ``data_root`` overrides the run's dataset
    root, which is relative to the folder training ran in.
    """
    from torchrl_compas import COMPASConfig, make_compas_world_model
    from torchrl_compas.data import load_dataset
    from torchrl_compas.training.helpers import action_spec_of

    run_dir = Path(run_dir)
    path = run_dir / LATEST
    if not path.exists():
        raise FileNotFoundError(f"No checkpoint at {str(path)!r}: is {str(run_dir)!r} a run folder of recipes/train.py?")
    saved = load_checkpoint(path, map_location=device)
    cfg = saved["config"]
    if data_root is not None:
        cfg["env"]["data_root"] = data_root
    dataset = load_dataset(dataset_path(cfg, "eval"), env=cfg["env"]["name"])
    if is_cswm(cfg):
        from torchrl_compas.baselines import CSWMConfig, make_cswm_world_model

        world_model = make_cswm_world_model(CSWMConfig.from_dict(saved["model_config"]), action_spec_of(dataset))
    else:
        world_model = make_compas_world_model(COMPASConfig.from_dict(saved["model_config"]), action_spec_of(dataset))
    world_model.load_state_dict(saved["model"])
    return world_model.to(device).eval(), dataset, cfg


def model_name(cfg: dict) -> str:
    """Display name of a run's model (``"C-SWM soft attention"``, ...)."""
    return MODEL_NAMES.get(cfg["model"]["preset"], cfg["model"]["preset"])
