"""Reading trained models back, from run folders or exported folders (recipes/evaluate.py,
recipes/compare.py, recipes/plan.py, recipes/fit_heads.py)."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from torchrl.data import OneHot

from torchrl_compas.baselines import CSWMWorldModel
from torchrl_compas.data import collect_dataset, load_dataset
from torchrl_compas.data.collect import collection_setup
from torchrl_compas.data.integrity import file_sha256
from torchrl_compas.io.checkpoint import LATEST, PREVIOUS, load_checkpoint, non_finite, save_checkpoint
from torchrl_compas.io.files import write_text
from torchrl_compas.io.saved import CONFIG, WEIGHTS
from torchrl_compas.modules import COMPASWorldModel
from torchrl_compas.pretrained import description, from_checkpoint, load_pretrained
from torchrl_compas.report.logs import scalars_dir
from torchrl_compas.training.config import (
    MODEL_NAMES,
    check_split,
    collect_hint,
    collection_options,
    dataset_path,
    image_size,
    is_cswm,
    split_spec,
    split_workers,
)
from torchrl_compas.training.helpers import action_spec_of

if TYPE_CHECKING:
    from torchrl_compas.data import COMPASDataset
    from torchrl_compas.protocol import SlotWorldModel


def collect_split(cfg: Any, split: str, *, progress: bool = True, overwrite: bool = False) -> Path:
    """Collect a training config's ``"train"`` or ``"eval"`` split into :func:`dataset_path`'s folder
    (the episodes, seed, frame size, collection policy and worker count the config names: the same
    episodes as the run's own); returns the folder."""
    path = dataset_path(cfg, split)
    spec = split_spec(cfg, split)
    env = cfg["env"]["name"]
    workers = split_workers(cfg, split) or 1
    setup = collection_setup(env, image_size(cfg), workers=workers, **collection_options(cfg))
    collect_dataset(env, path, **spec, image_size=image_size(cfg), progress=progress, overwrite=overwrite, **setup)
    return path


def load_run(
    run_dir: str | Path, device: str = "cpu", data_root: str | None = None, *, collect: bool = False
) -> tuple[SlotWorldModel, COMPASDataset, dict]:
    """``(world_model, eval dataset, config)`` of a run folder written by recipes/train.py, or of a
    folder written by recipes/export.py (:func:`is_export`).

    A run's checkpoint is read with ``torch.load(weights_only=True)``; the model (COMPAS or a C-SWM
    baseline) is rebuilt from its saved configuration. An export's weights are read without pickle
    and its training config from its ``training.json``. ``data_root`` overrides the run's dataset
    root, which is relative to the folder training ran in; ``collect`` collects a missing eval
    split first (random policy, the run's seed: the same episodes as the run's own).
    """
    run_dir = Path(run_dir)
    path = run_dir / LATEST
    if is_export(run_dir):
        saved, cfg = None, export_training(run_dir)["config"]
    elif not path.exists():
        raise _no_model(run_dir)
    else:
        saved = load_checkpoint(path, map_location=device)
        cfg = saved["config"]
    if data_root is not None:
        cfg["env"]["data_root"] = data_root
    split = dataset_path(cfg, "eval")
    if collect and not (split / "metadata.json").is_file():  # the split the run names, collected afresh
        collect_split(cfg, "eval")
    if not (split / "metadata.json").is_file():
        # the checkpoint's data_root is a plain string from the run folder: it is followed only to
        # a real dataset (load_dataset then checks its env and storage, and never unpickles)
        origin = (
            "--data-root" if data_root is not None else f"the checkpoint's env.data_root {cfg['env']['data_root']!r}"
        )
        raise FileNotFoundError(
            f"The eval split of run {str(run_dir)!r} is not at {str(split.resolve())!r} (from {origin}, "
            f"relative to {str(Path.cwd())!r}). Pass the folder that holds it with --data-root (data_root=), "
            f"collect it with --collect, or: {collect_hint(cfg, 'eval')}"
        )
    # the eval split is checked byte for byte against its collection's checksums: a report is only
    # ever computed on the data the run names (about a second per 100 MB)
    dataset = load_dataset(split, env=cfg["env"]["name"], verify=True)
    check_split(cfg, "eval", dataset.metadata, split)
    if saved is None:  # an export: its weights and description, read without pickle
        return load_pretrained(run_dir, device=device), dataset, cfg
    if "world_model" not in saved:  # an older checkpoint: the action spec comes from the data
        spec = action_spec_of(dataset)
        kind = CSWMWorldModel.kind if is_cswm(cfg) else COMPASWorldModel.kind
        described = description(kind, saved["model_config"], spec.shape[-1], discrete=isinstance(spec, OneHot))
        saved = {**saved, "world_model": described}
    return from_checkpoint(saved).to(device).eval(), dataset, cfg


TRAINING = "training.json"
"""What an exported folder keeps of its run besides the weights (recipes/export.py writes it): the
resolved training config (``config``: its env and eval split), ``step``, ``train_seconds`` and
``command``, the fields of a checkpoint without its optimiser and RNG states."""


def is_export(path: str | Path) -> bool:
    """Whether ``path`` is a folder of recipes/export.py (``model.safetensors`` + ``config.json``)
    rather than a training run (``checkpoint.pt``)."""
    path = Path(path)
    return path.is_dir() and (path / WEIGHTS).is_file() and (path / CONFIG).is_file() and not (path / LATEST).exists()


def exported_files(folder: str | Path) -> list[str]:
    """The files of an export (:data:`WEIGHTS`, :data:`CONFIG`, :data:`TRAINING`) that ``folder``
    holds: a folder with any of them is never a run folder."""
    return [name for name in (WEIGHTS, CONFIG, TRAINING) if (Path(folder) / name).exists()]


def export_training(path: str | Path) -> dict[str, Any]:
    """An exported folder's ``training.json``: ``{"config", "step", "train_seconds", "command"}``,
    with ``config`` the plain dict of its checkpoint's (which env, image size and eval split the
    model belongs to)."""
    file = Path(path) / TRAINING
    if not file.is_file():
        raise FileNotFoundError(
            f"{str(path)!r} is an exported model without {TRAINING}, which names its env and eval split: export "
            "the run again with recipes/export.py, or load the model alone with load_pretrained()."
        )
    try:
        record = json.loads(file.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{str(file)!r} is not valid JSON ({err}): export the run again.") from None
    cfg = record.get("config") if isinstance(record, dict) else None
    if not (isinstance(cfg, dict) and isinstance(cfg.get("env"), dict) and isinstance(cfg.get("model"), dict)):
        raise ValueError(f"{str(file)!r} holds no training config of recipes/train.py (config.env, config.model).")
    return record


def load_trained(path: str | Path, *, device: str = "cpu") -> tuple[SlotWorldModel, dict[str, Any]]:
    """``(world_model, checkpoint)`` of a run folder or an exported folder, without data: the
    checkpoint dict (``config``, ``model``, ``world_model``, ``step``, ``command``, ...) is the
    run's, or for an export the same fields rebuilt from its files (no optimiser, scheduler or
    RNG states: a model to use or refit, not a run to resume)."""
    path = Path(path)
    if is_export(path):
        world_model = load_pretrained(path, device=device)
        record = export_training(path)
        saved = {**record, "model": world_model.state_dict(), "world_model": json.loads((path / CONFIG).read_text())}
        return world_model, saved
    checkpoint = path / LATEST
    if not checkpoint.is_file():
        raise _no_model(path)
    saved = load_checkpoint(checkpoint, map_location=device)
    return from_checkpoint(saved, source=str(checkpoint)).to(device).eval(), saved


def _no_model(path: Path) -> FileNotFoundError:
    """The error for a folder that is neither a run nor an export."""
    return FileNotFoundError(
        f"No checkpoint at {str(path / LATEST)!r} and no exported model ({WEIGHTS} + {CONFIG}): is {str(path)!r} a "
        "run folder of recipes/train.py or a folder of recipes/export.py?"
    )


def model_name(cfg: dict) -> str:
    """Display name of a run's model (``"C-SWM soft attention"``, ...)."""
    return MODEL_NAMES.get(cfg["model"]["preset"], cfg["model"]["preset"])


RUN_ARTIFACTS = (
    "checkpoint.pt",
    "checkpoint.prev.pt",
    "checkpoint.pt.tmp",
    "checkpoint.bad.pt",
    "config.yaml",
    "logs",
    "metrics.json",
    "report.md",
    "slot_masks.png",
    "slots.png",
    "rollout.png",
    "rollout_labelled.png",
    "metrics_vs_horizon.png",
    "curves.png",
    "rollout.gif",
    "eval",
    "plans",
    "heads.json",
)
"""What recipes/train.py writes into a run folder, with the reports later recipes add to it (evaluate.py's
``eval/``, plan.py's ``plans/``, fit_heads.py's ``heads.json``): ``overwrite=true`` deletes them all.
``train.log`` is not among them: Hydra opens it before the run folder is claimed, and a new run
empties it."""


LOCK = ".lock"
"""The file a training holds locked in its run folder while it runs (:func:`lock_run_dir`)."""


def lock_run_dir(run_dir: str | Path) -> IO[str]:
    """Hold ``run_dir``'s lock for as long as the returned file stays open (the process's life, in
    ``recipes/train.py``): two trainings started at the same instant into one folder cannot both
    pass :func:`claim_run_dir`. The operating system drops the lock when the process ends, killed
    or not, so no stale lock outlives a run.

    Raises:
        RuntimeError: another process holds the lock.
    """
    run_dir = Path(run_dir)
    if run_dir.is_symlink() or (run_dir / LOCK).is_symlink():
        raise RuntimeError(
            f"{str(run_dir)!r} (or its {LOCK}) is a symbolic link: a run folder must be a folder of its own."
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    handle = open(run_dir / LOCK, "a+")  # noqa: SIM115 - held open on purpose: the lock lives with the file
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise RuntimeError(
            f"Another process (pid {holder}) is running in {str(run_dir)!r} (it holds {LOCK}): wait for it to end, or "
            "pick another folder."
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")  # who holds it, for the next one's message
    handle.flush()
    return handle


@contextmanager
def undone_on_failure(folder: str | Path, *, created: bool) -> Iterator[None]:
    """Run the block that writes into ``folder`` (whose lock :func:`lock_run_dir` holds); when it
    fails (a refusal, a full disk, a kill by Ctrl-C) take the lock file away, and the folder too
    when ``created`` (it did not exist before) and nothing else is in it, so a refused or failed
    command leaves no trace."""
    folder = Path(folder)
    try:
        yield
    except BaseException:
        (folder / LOCK).unlink(missing_ok=True)
        if created and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
        raise


def claim_run_dir(run_dir: str | Path, *, resume: bool, overwrite: bool, delete: bool = True) -> None:
    """Make sure a new run never lands silently on an old one.

    * ``resume``: the folder must hold a checkpoint to continue from.
    * otherwise a folder holding a run (:data:`RUN_ARTIFACTS`) is refused, unless ``overwrite``,
      which deletes those artifacts (only them) so that the new run starts clean.

    Args:
        run_dir: the run folder.
        resume, overwrite: the training config's flags (both true is an error).
        delete: carry out the deletion (False on the non-main ranks of a distributed run, which
            only check).

    Raises:
        ValueError: ``resume`` and ``overwrite`` together.
        FileNotFoundError: ``resume`` without a checkpoint.
        FileExistsError: a run is already there.
    """

    run_dir = Path(run_dir)
    if resume and overwrite:
        raise ValueError("resume=true and overwrite=true contradict each other: pick one.")
    links = [name for name in (*RUN_ARTIFACTS, "train.log") if (run_dir / name).is_symlink()]
    if links:  # a run's files are its own: never written (or deleted) through a link planted among them
        raise FileExistsError(
            f"{str(run_dir)!r} holds symbolic links where a run writes its files ({', '.join(links)}): remove them, "
            "or pick a new run_dir=..."
        )
    exported = exported_files(run_dir)
    if exported:  # never trained into, never deleted by overwrite=true
        raise FileExistsError(
            f"{str(run_dir)!r} holds an exported model ({', '.join(exported)}), not a run: pick another run_dir=..."
        )
    if resume:
        if not (run_dir / LATEST).exists() and not (run_dir / PREVIOUS).exists():
            left = [name for name in RUN_ARTIFACTS if (run_dir / name).exists()]
            fix = (
                f"it holds a run that stopped before its first checkpoint ({', '.join(left)}): start it again "
                "with overwrite=true instead of resume=true"
                if left
                else "is run_dir misspelt? Start a new run without resume=true"
            )
            raise FileNotFoundError(
                f"resume=true, but {str(run_dir)!r} holds no checkpoint ({LATEST}) to resume from: {fix}."
            )
        return
    present = [name for name in RUN_ARTIFACTS if (run_dir / name).exists()]
    if not present:
        return
    if not overwrite:
        resumable = (run_dir / LATEST).exists() or (run_dir / PREVIOUS).exists()
        fix = (
            "Continue it with resume=true, replace it with overwrite=true"
            if resumable
            else "It stopped before its first checkpoint, so it cannot be resumed: start it again with overwrite=true"
        )
        raise FileExistsError(
            f"{str(run_dir)!r} already holds a run ({', '.join(present)}). {fix}, or pick a new run_dir=..."
        )
    if delete:
        for name in present:
            target = run_dir / name
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink()


def claim_report_folder(out: str | Path, outputs: tuple[str, ...], *, overwrite: bool) -> Path:
    """Check, before any work, that a report recipe (plan.py, compare.py, plot.py) may write
    ``outputs`` into ``out``: never into a run or an export folder itself (their reports go to
    their ``plans/`` or ``evaluations/`` folders), and never over an earlier report unless
    ``overwrite`` (``--overwrite``). Returns ``out``.

    Raises:
        FileExistsError: ``out`` holds a run or an export, or an earlier report without ``overwrite``.
    """
    out = Path(out)
    owned = [name for name in (LATEST, PREVIOUS, "config.yaml") if (out / name).exists()] + exported_files(out)
    if owned:
        raise FileExistsError(
            f"--out {out} holds a run or an exported model ({', '.join(owned)}): reports never land among its files. "
            f"Leave --out out (a run's reports go to {out / 'plans'}), or pick another folder."
        )
    present = [name for name in outputs if (out / name).exists() or (out / name).is_symlink()]
    if present and not overwrite:
        raise FileExistsError(
            f"--out {out} already holds a report ({', '.join(present)}): pass --overwrite to replace it, or pick "
            "another --out."
        )
    return out


def truncate_scalar_logs(run_dir: str | Path, step: int) -> int:
    """Drop the rows after ``step`` from a run's CSV scalar logs (a resumed run logs the steps
    after its checkpoint again, and each step must appear once); returns the rows dropped."""
    dropped = 0
    for path in sorted(scalars_dir(run_dir).rglob("*.csv")):
        lines = path.read_text().splitlines()
        kept = [line for line in lines if line.strip() and int(float(line.split(",")[0])) <= step]
        if len(kept) != len(lines):
            dropped += len(lines) - len(kept)
            write_text(path, "".join(line + "\n" for line in kept))
    return dropped


def checkpoint_identity(run_dir: str | Path) -> dict[str, Any]:
    """``{"step", "sha256"}`` of a run's checkpoint (of an export's weights): recorded in
    ``metrics.json`` so that a report is reused only for the weights it was computed from."""

    if is_export(run_dir):  # an export: the step it was exported at, its weights file
        return {"step": int(export_training(run_dir)["step"]), "sha256": file_sha256(Path(run_dir) / WEIGHTS)}
    path = Path(run_dir) / LATEST
    return {"step": int(load_checkpoint(path)["step"]), "sha256": file_sha256(path)}


def check_refit_finite(world_model, out_dir: str | Path) -> None:
    """Refuse a refitted model with NaN or inf weights before anything is written to ``out_dir``
    (or anything of an earlier run there deleted).

    Raises:
        ValueError: the first tensors that hold them are named.
    """
    bad = non_finite(world_model.state_dict())
    if bad:
        raise ValueError(
            f"The refitted model holds non-finite weights ({', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}): "
            f"{str(out_dir)!r} is not written. Refit with a smaller learning rate."
        )


def save_refitted_run(
    run_dir: str | Path,
    out_dir: str | Path,
    world_model,
    *,
    saved: dict[str, Any] | None = None,
    command: str | None = None,
) -> Path:
    """Write ``out_dir``, a run folder that :func:`load_run` reads, holding ``world_model``'s
    weights (heads refitted on a trained run, say): ``run_dir``'s config.yaml when it has one,
    and its checkpoint (``saved``, default read from ``run_dir``) without the optimiser,
    scheduler and RNG states (not a run to resume), with ``command`` appended to its commands.
    Returns the checkpoint's path.

    Raises:
        ValueError: ``world_model`` holds NaN or inf weights (nothing is written).
    """
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    saved = load_checkpoint(run_dir / LATEST) if saved is None else saved
    check_refit_finite(world_model, out_dir)
    state = {k: v for k, v in saved.items() if k not in ("optimizer", "scheduler", "rng")}
    state["model"] = world_model.state_dict()
    out_dir.mkdir(parents=True, exist_ok=True)
    if (run_dir / "config.yaml").is_file():
        write_text(out_dir / "config.yaml", (run_dir / "config.yaml").read_text())
    if command is not None:
        earlier = saved.get("command", [])  # training's is one string, a refit's a list of them
        state["command"] = [earlier, command] if isinstance(earlier, str) else [*earlier, command]
    return save_checkpoint(out_dir / LATEST, state)
