"""Export a trained run as a shareable folder: ``python recipes/export.py RUN_DIR OUT_DIR``.

    python recipes/export.py runs/shapes-small-seed0 exports/shapes-small-seed0

OUT_DIR gets ``model.safetensors`` (the weights), ``config.json`` (what rebuilds the model),
``training.json`` (the run's resolved training config, step and command: its env and eval split,
so that ``recipes/evaluate.py OUT_DIR`` and the other recipes take the export like a run), the
run's figures, and a model card ``README.md``: the data, the evaluation protocol, the metrics table
with the copy baseline, the figures and the training command. Load it anywhere, without the
dataset and without unpickling anything::

    from torchrl_compas import COMPASWorldModel
    world_model = COMPASWorldModel.from_pretrained("exports/shapes-small-seed0")

(``CSWMWorldModel.from_pretrained`` for a C-SWM run.) Runs whose checkpoint predates the model
description read the action spec from their eval dataset (``--data-root`` as in evaluate.py).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from tqdm.auto import tqdm

from torchrl_compas.io.checkpoint import LATEST, load_checkpoint
from torchrl_compas.io.files import atomic_output, write_text
from torchrl_compas.metrics.diagnostics import collapse_warnings
from torchrl_compas.pretrained import CARD, CONFIG, WEIGHTS, from_checkpoint, save_pretrained
from torchrl_compas.report import markdown_table
from torchrl_compas.report.evaluation import read_metrics
from torchrl_compas.training.runs import (
    LOCK,
    RUN_ARTIFACTS,
    TRAINING,
    load_run,
    lock_run_dir,
    model_name,
    undone_on_failure,
)

FIGURES = ("slot_masks.png", "rollout.png", "rollout.gif")
EXPORT_FILES = (WEIGHTS, CONFIG, CARD, TRAINING, "config.yaml", *FIGURES)
"""What an export folder holds (``--overwrite`` removes them first)."""
RUN_FILES = tuple(n for n in RUN_ARTIFACTS if n.startswith("checkpoint") or n in ("logs", "metrics.json", "eval"))
"""What only a training run's folder holds: an export never goes there."""


def model_card(run: Path, saved: dict, title: str) -> str:
    """The README of an exported model: data, protocol, metrics against copy, figures, command."""
    cfg = saved["config"]
    env, model = cfg["env"], cfg["model"]
    lines = [
        f"# {title} on {env['name']}",
        "",
        f"A torchrl_compas world model: `{model['preset']}` preset, trained {saved['step']} steps "
        f"({saved.get('train_seconds', 0.0) / 60:.1f} training minutes), exported from `{run.name}`.",
        "",
        "```python",
        "from torchrl_compas.pretrained import load_pretrained",
        "",
        'world_model = load_pretrained(".")  # model.safetensors + config.json: no dataset, no pickle',
        "```",
        "",
        "## Data",
        "",
        f"- env `{env['name']}`, {env['train_episodes']} train / {env['eval_episodes']} eval episodes of "
        f"{env['steps']} steps, random policy, data seed {env.get('data_seed', 0)} "
        "(`recipes/collect.py` writes the same splits)",
        f"- frames {saved['model_config'].get('tokenizer', {}).get('image_size', model.get('image_size'))} px",
        "",
        "## Training",
        "",
        "```bash",
        *_commands(saved, f"python recipes/train.py  # overrides not recorded: see {TRAINING}"),
        "```",
        "",
        f"The resolved configuration is `{TRAINING}` (`config`).",
        "",
    ]
    metrics = run / "metrics.json"
    if metrics.is_file():
        result = read_metrics(metrics)
        lines += ["## Evaluation", "", markdown_table(result, title=f"{title}: HITS@1 / MRR", model_name=title)]
    else:
        lines += ["## Evaluation", "", "The run has no `metrics.json`: evaluate it with `recipes/evaluate.py`.", ""]
    lines += _warnings_section(run, read_metrics(metrics) if metrics.is_file() else {})
    figures = [name for name in FIGURES if (run / name).is_file()]
    if figures:
        lines += ["## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    return "\n".join(lines)


def _commands(saved: dict, default: str) -> list[str]:
    """The commands that made a checkpoint: training's (a string), then any refit's (a list)."""
    command = saved.get("command", default)
    return [command] if isinstance(command, str) else [str(c) for c in command]


def _warnings_section(run: Path, result: dict) -> list[str]:
    """The card's "Diagnostics and warnings": the final collapse diagnostics and their warnings, and
    every warning the run printed while training (``train.log``), so a collapsed model's card says so."""
    lines = ["## Diagnostics and warnings", ""]
    diag = result.get("diagnostics")
    if diag:
        shown = {k: v for k, v in diag.items() if isinstance(v, (int, float))}
        lines += ["| diagnostic | value |", "|---|---|"] + [f"| {k} | {v:.4g} |" for k, v in shown.items()] + [""]
        final = collapse_warnings(diag)
        lines += [f"- final: {w}" for w in final] or ["- final: none"]
    log = run / "train.log"
    text = log.read_text() if log.is_file() else ""
    during = [line.strip() for line in text.splitlines() if line.startswith("warning")]
    lines += [f"- {w}" for w in during] or ["- none while training"]
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description="Export a trained run (weights, config, model card).")
    parser.add_argument("run", type=Path, help="a run folder of recipes/train.py")
    parser.add_argument("out", type=Path, help="the folder to write")
    parser.add_argument("--data-root", default=None, help="for runs whose checkpoint predates the model description")
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier export in OUT (never a run)")
    args = parser.parse_args()
    checkpoint = args.run / LATEST
    if not checkpoint.is_file():
        raise SystemExit(f"No checkpoint at {checkpoint}: is {args.run} a run folder of recipes/train.py?")
    if args.out.resolve() == args.run.resolve():
        raise SystemExit("OUT must differ from RUN: an export goes into a folder of its own.")
    runs = [name for name in RUN_FILES if (args.out / name).exists()]
    if runs:  # an export inside a run folder would shadow the run's own checkpoint (load_pretrained)
        raise SystemExit(f"{args.out} holds a training run ({', '.join(runs)}): export into a folder of its own.")
    present = [name for name in EXPORT_FILES if (args.out / name).exists() or (args.out / name).is_symlink()]
    if present and not args.overwrite:  # refused before the lock: a refusal leaves nothing in OUT
        raise SystemExit(
            f"{args.out} already holds an export ({', '.join(present)}): pick another OUT, or pass --overwrite."
        )
    created = not args.out.exists()
    try:  # one writer per folder: another export or a training into OUT is refused with its pid
        lock = lock_run_dir(args.out)  # noqa: F841 - held until the process ends
    except RuntimeError as err:
        raise SystemExit(str(err)) from None
    for name in present:  # the whole earlier export goes (its figures too); a symlink is removed, not followed
        (args.out / name).unlink()
    figures = [name for name in FIGURES if (args.run / name).is_file()]
    with undone_on_failure(args.out, created=created):  # then the lock and a folder made here go too
        try:
            paths = _write_export(args, checkpoint, figures)
        except BaseException:  # a full disk, a kill, a bad checkpoint: no half export is left behind
            for name in EXPORT_FILES:
                (args.out / name).unlink(missing_ok=True)
            raise
    (args.out / LOCK).unlink(missing_ok=True)  # the export is whole: no lock file left among its files
    print(f"exported {args.run} to {args.out}: {', '.join(p.name for p in paths.values())} ({CARD} is the model card)")


def _write_export(args: argparse.Namespace, checkpoint: Path, figures: list[str]) -> dict[str, Path]:
    """Write the export's files into ``args.out`` (each one atomically); returns their paths."""
    with tqdm(total=4 + len(figures), desc="export", unit="file", dynamic_ncols=True) as bar:
        bar.set_postfix_str("reading the checkpoint")
        saved = load_checkpoint(checkpoint)
        if "world_model" in saved:
            world_model = from_checkpoint(saved).eval()
        else:
            world_model, _, _ = load_run(args.run, data_root=args.data_root)
        bar.update(1)
        bar.set_postfix_str("writing weights, config and model card")
        title = model_name(saved["config"])
        paths = save_pretrained(world_model, args.out, card=model_card(args.run, saved, title))
        paths["training"] = args.out / TRAINING
        record = {k: saved.get(k) for k in ("config", "step", "train_seconds", "command")}
        write_text(paths["training"], json.dumps(record, indent=2) + "\n")
        bar.update(3)
        for name in figures:
            bar.set_postfix_str(name)
            with atomic_output(args.out / name) as tmp:
                shutil.copy2(args.run / name, tmp)
            bar.update(1)
    return paths


if __name__ == "__main__":
    main()
