"""What an evaluation writes: paper-style tables (Tables 1-3) from
:func:`~torchrl_compas.metrics.evaluate` results, ``metrics.json``, ``report.md`` and its pictures."""

from __future__ import annotations

import json
import shutil
import statistics
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDict

from torchrl_compas import keys as K
from torchrl_compas.envs import DISTINCT_RESET_FRAME
from torchrl_compas.io.files import write_text
from torchrl_compas.metrics.diagnostics import collapse_warnings
from torchrl_compas.report import figures
from torchrl_compas.report.images import rollout_image, save_gif, save_png, slot_masks_image

if TYPE_CHECKING:
    from torchrl_compas.protocol import SlotWorldModel


BINDING_SUMMARY = ("fg_ari", "mbo", "own_slot_share")
"""The binding figures a table shows (:func:`~torchrl_compas.metrics.binding.summarize`)."""


def binding_line(binding: dict[str, Any]) -> str:
    """One sentence of a result's ``binding`` (values or (mean, std))."""
    per_object = ", ".join(f"{name} {_cell(v)}" for name, v in binding.get("own_slot_by_object", {}).items())
    return (
        f"Binding (argmax slot masks of {binding['frames']} start frames against the label maps): FG-ARI "
        f"{_cell(binding['fg_ari'])}, mBO {_cell(binding['mbo'])}, every object in a slot of its own in "
        f"{_cell(binding['own_slot_share'])} of the frames" + (f"; per object: {per_object}." if per_object else ".")
    )


def aggregate(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over runs (e.g. seeds) of every metric: ``{name: {h: {metric: (mean, std)}}}``."""
    if not results:
        raise ValueError("aggregate needs at least one result.")
    out: dict[str, Any] = {"protocol": {**results[0]["protocol"], "runs": len(results)}}

    def mean_std(values: list[float]) -> tuple[float, float]:
        return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0

    if all("fg_ari" in r for r in results):
        out["fg_ari"] = mean_std([float(r["fg_ari"]) for r in results])
    if all("binding" in r for r in results):
        out["binding"] = {k: mean_std([float(r["binding"][k]) for r in results]) for k in BINDING_SUMMARY}
        out["binding"]["frames"] = results[0]["binding"]["frames"]
        names = set.intersection(*(set(r["binding"]["own_slot_by_object"]) for r in results))
        out["binding"]["own_slot_by_object"] = {
            n: mean_std([float(r["binding"]["own_slot_by_object"][n]) for r in results])
            for n in results[0]["binding"]["own_slot_by_object"]
            if n in names
        }
    for name in ("model", "copy"):
        out[name] = {}
        for h in results[0][name]:
            out[name][h] = {}
            for metric in results[0][name][h]:
                values = [float(r[name][h][metric]) for r in results]
                std = statistics.stdev(values) if len(values) > 1 else 0.0
                out[name][h][metric] = (statistics.fmean(values), std)
    return out


def _cell(value) -> str:
    if isinstance(value, tuple):
        return f"{value[0]:.2f} ± {value[1]:.2f}"
    return f"{value:.2f}"


def _ranking_header(horizons: list) -> tuple[str, str]:
    """Header and rule of a ranking table: k steps x (MRR, HITS@1), as the paper's tables."""
    head = "| model | " + " | ".join(f"{h} step MRR | {h} step HITS@1" for h in horizons) + " |"
    return head, "|---|" + "---|---|" * len(horizons)


def _ranking_row(label: str, metrics: dict, horizons: list) -> str:
    """One row: ``metrics[h]['mrr']`` and ``['hits_at_1']`` per horizon (values or (mean, std))."""
    cells = [f"{_cell(metrics[h]['mrr'])} | {_cell(metrics[h]['hits_at_1'])}" for h in horizons]
    return f"| {label} | " + " | ".join(cells) + " |"


def markdown_table(result: dict[str, Any], title: str = "COMPAS", model_name: str = "COMPAS") -> str:
    """Rows model and copy baseline; columns k steps x (MRR, HITS@1), as the paper's tables; then
    the pixel errors of the decoded predictions. Takes a single result or :func:`aggregate`'s."""
    horizons = list(result["model"])
    proto = result["protocol"]
    head, rule = _ranking_header(horizons)
    rows = [
        _ranking_row(model_name, result["model"], horizons),
        _ranking_row("copy baseline", result["copy"], horizons),
    ]
    pixel_table: list[str] = []
    if "mse" in result["model"][horizons[0]]:
        pix_head = "| model | " + " | ".join(f"{h} step MSE | {h} step PSNR (dB)" for h in horizons) + " |"
        pixel_table = ["", pix_head, rule]
        for name, label in (("model", model_name), ("copy", "copy baseline")):
            cells = [f"{_fmt_small(result[name][h]['mse'])} | {_cell(result[name][h]['psnr'])}" for h in horizons]
            pixel_table.append(f"| {label} | " + " | ".join(cells) + " |")
    notes = [caption(proto)]
    if "binding" in result:
        notes.append(binding_line(result["binding"]))
    if pixel_table:
        notes.append("MSE: mean over the pool's frames in [0, 1]; PSNR: of that mean MSE (torchmetrics' convention).")
    return "\n".join([f"### {title}", "", head, rule, *rows, *pixel_table, "", *notes, ""])


def caption(protocol: dict[str, Any]) -> str:
    """One line: pool, tie rule, seed, runs, distance and start steps of a result's protocol."""
    runs = protocol.get("runs", 1)
    rule = DISTANCE_NAMES.get(protocol.get("distance_rule", "hungarian"), protocol.get("distance_rule"))
    return (
        f"Pool {protocol['pool_size']} episodes, ties {protocol['ties']}, seed {protocol['seed']}"
        + (f", mean ± std over {runs} runs" if runs != 1 else "")
        + f". Distance: {rule}. Start steps are drawn once per episode for the largest horizon"
        + (f" ({max(protocol['horizons'])})" if protocol.get("horizons") else "")
        + ", so a horizon's numbers depend on the horizons evaluated with it."
    )


DISTANCE_NAMES = {
    "hungarian": "Hungarian-matched slots",
    "flat": "objects in their own order (C-SWM's flattened L2)",
    "mixed": "Hungarian-matched slots for COMPAS, objects in their own order (flattened L2) for C-SWM",
}


def comparison_table(results: dict[str, dict[str, Any]], title: str) -> str:
    """One paper-style table over several models on one env: a row per model (name -> result,
    single or :func:`aggregate`'d), then the copy baseline of each model's encoder.

    Each model's row uses its own protocol's distance; the caption names them."""
    if not results:
        raise ValueError("comparison_table needs at least one result.")
    first = next(iter(results.values()))
    horizons = list(first["model"])
    for name, res in results.items():
        if list(res["model"]) != horizons:
            raise ValueError(f"{name} was evaluated at horizons {list(res['model'])}, the others at {horizons}.")
    head, rule = _ranking_header(horizons)
    rows = [_ranking_row(name, res["model"], horizons) for name, res in results.items()]
    rows += [_ranking_row(f"copy baseline ({name} encoder)", res["copy"], horizons) for name, res in results.items()]
    rules = {res["protocol"].get("distance_rule", "hungarian") for res in results.values()}
    counts = {res["protocol"].get("runs", 1) for res in results.values()}
    runs = counts.pop() if len(counts) == 1 else "each model's"
    proto = {**first["protocol"], "distance_rule": rules.pop() if len(rules) == 1 else "mixed", "runs": runs}
    return "\n".join([f"### {title}", "", head, rule, *rows, "", caption(proto), ""])


def diagnostics_table(diagnostics: dict[str, Any]) -> list[str]:
    """Report lines: the collapse diagnostics (:func:`~torchrl_compas.metrics.diagnostics.diagnose`)
    and the warnings they raise."""

    rows = [f"| {name} | {value:.4g} |" for name, value in diagnostics.items() if not isinstance(value, tuple)]
    warnings = collapse_warnings(diagnostics)
    verdict = [f"- **{w}**" for w in warnings] or ["- no collapse detected"]
    return ["Collapse diagnostics (held-out transitions; see torchrl_compas.metrics.diagnostics):", "",
            "| diagnostic | value |", "|---|---|", *rows, "", *verdict, ""]  # fmt: skip


def _fmt_small(value) -> str:
    if isinstance(value, tuple):
        return f"{value[0]:.5f} ± {value[1]:.5f}"
    return f"{value:.5f}"


def _jsonable(result: dict[str, Any]) -> dict[str, Any]:

    return json.loads(json.dumps(result, default=float))


PROTOCOL_KEYS = ("pool_size", "ties", "seed", "horizons", "distance_rule")
"""What makes two evaluations comparable (``result["protocol"]`` entries)."""


def same_protocol(saved: dict[str, Any], protocol: dict[str, Any]) -> bool:
    """True when a saved ``metrics.json`` protocol equals ``protocol`` on :data:`PROTOCOL_KEYS`
    (a report from before ``distance_rule`` was recorded counts as Hungarian).

    Examples:
        >>> p = {"pool_size": 30, "ties": "optimistic", "seed": 0, "horizons": [1], "distance_rule": "hungarian"}
        >>> same_protocol({k: v for k, v in p.items() if k != "distance_rule"}, p), same_protocol({**p, "seed": 1}, p)
        (True, False)
    """
    return all(saved.get(k, "hungarian" if k == "distance_rule" else None) == protocol[k] for k in PROTOCOL_KEYS)


def protocol_folder(protocol: dict[str, Any]) -> str:
    """A folder name for an evaluation protocol, e.g. ``pool30-optimistic-hungarian-seed0-h1_5_10``
    (``poolall`` for every episode): reports under other protocols than the training-time one
    go to ``RUN/eval/<this>/``.

    Examples:
        >>> p = {"pool_size": 30, "ties": "optimistic", "distance_rule": "hungarian", "seed": 0, "horizons": [1, 5, 10]}
        >>> protocol_folder(p)
        'pool30-optimistic-hungarian-seed0-h1_5_10'
    """
    pool = protocol.get("pool_size")
    return (f"pool{pool if pool is not None else 'all'}-{protocol['ties']}-{protocol.get('distance_rule', 'hungarian')}"
            f"-seed{protocol['seed']}-h{'_'.join(str(h) for h in protocol['horizons'])}")  # fmt: skip


def read_metrics(path) -> dict[str, Any]:
    """A ``metrics.json`` as :func:`~torchrl_compas.metrics.evaluate` returned it (JSON stores the
    horizons as strings; they come back as ints)."""

    result = json.loads(Path(path).read_text())
    for name in ("model", "copy"):
        result[name] = {int(h): v for h, v in result[name].items()}
    return result


@torch.no_grad()
def episode_pictures(
    world_model: SlotWorldModel, dataset, steps: int = 10, start: int | None = None
) -> dict[str, torch.Tensor]:
    """The pictures of eval episode 0 that reports and validation logs show.

    Args:
        world_model: the model.
        dataset: the eval split.
        steps: frames predicted (at most the episode's length after ``start``).
        start: the pictured start frame; default 0, or 1 for envs whose reset observation is
            unlike any later frame (:data:`~torchrl_compas.envs.DISTINCT_RESET_FRAME`: Pong's olive
            reset frame, which would make the picture about a colour change).

    Returns:
        ``frames [F, 3, H, W]`` (up to four frames of the ``steps`` from ``start``), their time steps
        ``frame_steps [F]`` and, when the dataset has them, ``labels [F, H, W]``; for a model with
        slot masks, their ``attention [F, K, N]``; for a model that predicts frames, ``start``
        (the start frame), ``start_step``, ``actions [T, A]``, ``real`` (the T frames after it,
        uint8), ``predicted`` (decoded, float in [0, 1]) and ``side_by_side`` (real beside
        predicted, uint8 ``[T, 3, H, 2W]``), with ``T = min(steps, episode length - 1 - start)``.
    """

    ep = dataset.episode(0)
    if start is None:
        start = 1 if dataset.env in DISTINCT_RESET_FRAME else 0
    if not 0 <= start < dataset.steps - 1:
        raise ValueError(
            f"start={start} must lie in [0, {dataset.steps - 1}) (the eval episodes have {dataset.steps} steps)."
        )
    steps = min(steps, dataset.steps - 1 - start)
    keys = world_model.keys
    frame_steps = start + torch.arange(0, steps, max(1, steps // 4))[:4]
    frames = ep[K.PIXELS][frame_steps]
    out = {"frames": frames, "frame_steps": frame_steps}
    if "labels" in ep.keys():
        out["labels"] = ep["labels"][frame_steps]
    td = world_model.encode(TensorDict({keys.pixels: frames}, batch_size=[len(frames)]))
    if world_model.has_slot_masks:
        out["attention"] = td.get(keys.slot_attention)
        out["slots"] = td.get(keys.slots)
    if world_model.has_decoder and world_model.predicts_tokens:
        # predicted frames exist only for token dynamics (not C-SWM, not the slot-space head)
        actions = ep[K.ACTION][None, start : start + steps].float()
        first = TensorDict({keys.pixels: ep[K.PIXELS][start : start + 1]}, batch_size=[1])
        tokens = world_model.rollout(first, actions).get(keys.tokens)
        real, pred = ep[K.PIXELS][start + 1 : start + steps + 1], world_model.decode(tokens[0]).cpu()
        side_by_side = torch.cat([real, pred.clamp(0, 1).mul(255).round().to(torch.uint8)], dim=-1)
        out.update(start=ep[K.PIXELS][start], start_step=start, actions=actions[0], real=real, predicted=pred,
                   side_by_side=side_by_side)  # fmt: skip
    return out


def write_evaluation(
    run_dir, result: dict[str, Any], world_model: SlotWorldModel | None = None, dataset=None, title: str = "COMPAS"
) -> dict:
    """Write ``metrics.json``, ``report.md`` and (given the model and data) the figures
    ``slot_masks.png`` and ``rollout.png`` into ``run_dir``. Returns the written paths.

    Each file is written whole (:mod:`~torchrl_compas.io.files`); a report folder this call
    created is removed again when a write fails (a full disk), so no half report is left."""

    run_dir = Path(run_dir)
    created = not run_dir.exists()
    try:
        return _write_evaluation(run_dir, result, world_model, dataset, title)
    except BaseException:
        if created and run_dir.is_dir():
            shutil.rmtree(run_dir)
        raise


def _write_evaluation(run_dir: Path, result: dict[str, Any], world_model, dataset, title: str) -> dict:
    run_dir.mkdir(parents=True, exist_ok=True)
    paths = {"metrics": run_dir / "metrics.json", "report": run_dir / "report.md"}
    write_text(paths["metrics"], json.dumps(_jsonable(result), indent=2))
    lines = [f"# {title}: evaluation", "", markdown_table(result, title=title, model_name=title)]
    if "fg_ari" in result and "binding" not in result:  # reports written before the binding metrics
        lines += [f"FG-ARI of the slot masks against the object label maps: {_cell(result['fg_ari'])}", ""]
    if "diagnostics" in result:
        lines += diagnostics_table(result["diagnostics"])
    labelled = figures.available()  # the labelled matplotlib figures need matplotlib
    if world_model is not None and dataset is not None:
        pictures = episode_pictures(world_model, dataset)
        frames = pictures["frames"]
        if "attention" in pictures:
            attn = pictures["attention"]
            image = slot_masks_image(frames, attn, steps=pictures["frame_steps"].tolist())
            paths["slot_masks"] = save_png(run_dir / "slot_masks.png", image)
            lines += ["", "Slot attention (C-SWM: object feature maps) over frames of eval episode 0 "
                      "(frame, then each slot's mask):", "", "![slot masks](slot_masks.png)"]  # fmt: skip
            if labelled:
                fig = figures.slots_figure(frames, attn, labels=pictures.get("labels"),
                                           steps=pictures["frame_steps"].tolist(), slots=pictures["slots"],
                                           title=f"{title}: slots on eval episode 0")  # fmt: skip
                paths["slots_figure"] = figures.save_figure(fig, run_dir / "slots.png")
                lines += ["", "Each frame (a row per time step), its ground-truth segmentation when the data "
                          "has labels, the argmax-slot segmentation with its FG-ARI, then every slot's mask "
                          "with its share of the frame (slots matched across rows: one colour, one slot):", "",
                          "![slots](slots.png)"]  # fmt: skip
        if "real" in pictures:
            real, pred = pictures["real"], pictures["predicted"]
            start = pictures["start_step"]
            image = rollout_image(real, pred, start=start, actions=pictures["actions"], env=dataset.env)
            paths["rollout"] = save_png(run_dir / "rollout.png", image)
            steps = [f"t={start + k + 1}: {k + 1} steps from t={start}" for k in range(len(real))]
            paths["rollout_gif"] = save_gif(run_dir / "rollout.gif", pictures["side_by_side"], captions=steps,
                                            panels=["ground truth", "prediction"])  # fmt: skip
            lines += ["", f"Eval episode 0, {len(real)} steps from frame {start}: real frames (top), predicted "
                      "(bottom); rollout.gif plays them side by side:", "", "![rollout](rollout.png)"]  # fmt: skip
            if labelled:
                fig = figures.rollout_figure(real, pred, pictures["actions"], start=pictures["start"], env=dataset.env,
                                             title=f"{title}: eval episode 0 from frame {start}")  # fmt: skip
                paths["rollout_figure"] = figures.save_figure(fig, run_dir / "rollout_labelled.png")
                lines += ["", "The same rollout, labelled: each column's step and action, and the pixel "
                          "error of the model and of copying the start frame:", "",
                          "![labelled rollout](rollout_labelled.png)"]  # fmt: skip
    if labelled:
        fig = figures.horizon_figure({title: result}, title=title)
        paths["horizon_figure"] = figures.save_figure(fig, run_dir / "metrics_vs_horizon.png")
        lines += ["", "HITS@1 and MRR against the horizon (copy baseline dashed):", "",
                  "![metrics against the horizon](metrics_vs_horizon.png)"]  # fmt: skip
    write_text(paths["report"], "\n".join(lines) + "\n")
    return paths
