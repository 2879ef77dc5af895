"""Train COMPAS (or a C-SWM baseline) on a collected dataset: ``python recipes/train.py [hydra overrides]``.

    python recipes/train.py                                   # quick CPU demo on a small Pong dataset
    python recipes/train.py experiment=paper env=trifinger_push precision=bf16
    python recipes/train.py resume=true                       # continue an interrupted run
    python recipes/train.py model=cswm_soft experiment=paper   # a C-SWM baseline, its own hyperparameters
    torchrun --nproc_per_node=2 recipes/train.py device=cpu   # data parallel over 2 processes

The config lives next to this script (config/train.yaml and its groups); the run folder gets the
resolved config.yaml, the TorchRL logs and checkpoint.pt.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from torchrl_compas.data import load_dataset
from torchrl_compas.io import checkpoint as ckpt
from torchrl_compas.io.files import write_text
from torchrl_compas.metrics import evaluate
from torchrl_compas.metrics.diagnostics import collapse_warnings, diagnose
from torchrl_compas.models.code_split import split_dead_codes
from torchrl_compas.pretrained import describe
from torchrl_compas.report import figures, markdown_table, write_evaluation
from torchrl_compas.report.logs import logged_tags
from torchrl_compas.training.config import (
    MODEL_NAMES,
    TrainConfig,
    check_config,
    check_phases,
    check_split,
    collect_hint,
    dataset_path,
    is_cswm,
)
from torchrl_compas.training.distributed import (
    average_gradients,
    broadcast_parameters,
    cleanup,
    init_distributed,
    shard,
)
from torchrl_compas.training.helpers import (
    action_spec_of,
    build_model,
    flat_hparams,
    make_logger,
    make_optimizer,
    native_bf16,
    step_seed,
    validate,
    validation_media,
)
from torchrl_compas.training.loop import schedule_step, train_step
from torchrl_compas.training.runs import (
    checkpoint_identity,
    claim_run_dir,
    collect_split,
    lock_run_dir,
    truncate_scalar_logs,
)

ConfigStore.instance().store(name="train_schema", node=TrainConfig)


class TrainingDiverged(RuntimeError):
    """A non-finite loss: the run stops, the last good checkpoint stays."""


def get_dataset(cfg: DictConfig, split: str, ctx, batch_size: int):
    """Load a split, collecting it first (on rank 0) when missing (or always, with
    ``env.overwrite``) and ``env.collect`` is true."""
    path = dataset_path(cfg, split)
    if ctx.is_main and (cfg.env.overwrite or not (path / "metadata.json").exists()):
        if not cfg.env.collect:
            raise FileNotFoundError(
                f"No {split} dataset at {str(path)!r} and env.collect=false. Collect it with "
                f"`{collect_hint(cfg, split)}`, or run with env.collect=true."
            )
        collect_split(cfg, split, progress=cfg.progress, overwrite=cfg.env.overwrite)
    if ctx.distributed:
        torch.distributed.barrier()
    dataset = load_dataset(path, horizon=1, batch_size=batch_size, env=cfg.env.name)
    check_split(cfg, split, dataset.metadata, path)
    return dataset


def check_resumable(saved: dict, cfg: DictConfig, model_cfg=None) -> None:
    """A resumed run must continue exactly the run in the checkpoint: the same env, model,
    optimisation, seed and precision (refused otherwise, naming the keys). Only the length may
    change (``optim.max_steps`` / ``optim.epochs``), and only with a constant learning rate,
    because a cosine schedule is drawn over the whole length. Without ``model_cfg`` (before the
    data is loaded) the built architecture is not compared."""
    now = OmegaConf.to_container(cfg, resolve=True)
    then = saved["config"]
    # how and where the data is fetched may change (collector processes, collect/overwrite, a moved
    # data_root: the split's metadata is checked against the config on loading), not what it is
    fetch = ("workers", "collect", "overwrite", "data_root")
    differ = [f"env.{k}" for k in now["env"] if k not in fetch and then["env"].get(k) != now["env"][k]]
    differ += ["model"] if then.get("model") != now["model"] else []
    if model_cfg is not None and saved["model_config"] != model_cfg.to_dict():
        differ.append("model architecture")
    length = ("max_steps", "epochs")
    for k, value in now["optim"].items():
        old = then["optim"].get(k)
        if k == "allow_dvae_only":  # a permission for the length, not part of the run
            continue
        if old != value and (k not in length or now["optim"]["lr_schedule"] != "constant"):
            why = (
                f" (lr_schedule={now['optim']['lr_schedule']} spreads its rates over the run's length)"
                if k in length
                else ""
            )
            differ.append(f"optim.{k} {old!r} -> {value!r}{why}")
    differ += [f"{k} {then.get(k)!r} -> {now[k]!r}" for k in ("seed", "precision") if then.get(k) != now[k]]
    if differ:
        raise ValueError(
            f"The checkpoint in {cfg.run_dir!r} comes from another config ({'; '.join(differ)}). A resumed run "
            f"continues the same run: resume with the run's own config.yaml, or start a new run_dir "
            f"(overwrite=true replaces this one)."
        )


@hydra.main(version_base="1.3", config_path="config", config_name="train")
def main(cfg: DictConfig) -> None:
    check_config(cfg)
    # the command line that made this run (the exported model card quotes it)
    overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    launcher = ["compas-train"] if Path(sys.argv[0]).name == "compas-train" else ["python", "recipes/train.py"]
    command = " ".join([*launcher, *overrides])
    if cfg.threads is not None:
        torch.set_num_threads(int(cfg.threads))  # two runs with 2 threads each on 2 cores ran 5-8x slower
    ctx = init_distributed(cfg.device)
    run_dir = Path(cfg.run_dir)
    device = ctx.device
    # before any work: one training per folder at a time, a new run never lands on an old one, a
    # resume needs a checkpoint
    lock = lock_run_dir(run_dir) if ctx.is_main else None  # noqa: F841 - held until the process ends
    claim_run_dir(run_dir, resume=cfg.resume, overwrite=cfg.overwrite, delete=ctx.is_main)
    if ctx.is_main and not cfg.resume and (run_dir / "train.log").exists():
        (run_dir / "train.log").write_text("")  # Hydra's log file; our lines go there too (a resume appends)

    ckpt_path = run_dir / ckpt.LATEST
    saved = None
    if cfg.resume:  # read once; a resume of another config is refused before any data is collected
        if not ckpt_path.exists():  # a kill between the two renames of a save leaves only the previous one
            os.replace(run_dir / ckpt.PREVIOUS, ckpt_path)
        saved = ckpt.load_checkpoint(ckpt_path, map_location=device)
        check_resumable(saved, cfg)

    # Data: (t, t+1) transitions from the train split, held-out episodes for validation.
    train_ds = get_dataset(cfg, "train", ctx, cfg.optim.batch_size)
    needs_eval = cfg.validation.every > 0 or cfg.validation.final_eval
    val_ds = get_dataset(cfg, "eval", ctx, cfg.optim.batch_size) if needs_eval else None

    # Seeding: one block, after data (collection draws from the RNG). The model init comes from
    # it; batches and noise are then re-seeded from (seed, step) at every step.
    torch.manual_seed(cfg.seed)

    # Model (COMPAS or a C-SWM baseline), loss, optimiser, schedules.
    cswm = is_cswm(cfg)
    world_model, loss_fn, model_cfg = build_model(cfg, action_spec_of(train_ds))
    world_model, loss_fn = world_model.to(device), loss_fn.to(device)
    o = cfg.optim
    params = [p for p in world_model.parameters() if p.requires_grad]
    transitions = train_ds.num_episodes * (train_ds.steps - 1)
    total_steps = int(o.max_steps) if o.max_steps is not None else math.ceil(o.epochs * transitions / o.batch_size)
    check_phases(o, total_steps, cswm=cswm)  # optim.epochs: known only now
    optimizer, scheduler = make_optimizer(world_model, o, total_steps)

    # Resume: model, optimiser, scheduler, step and RNG states from the last checkpoint.
    step = 0
    train_seconds = 0.0  # wall time in training steps, without validation and checkpoints
    if saved is not None:
        check_resumable(saved, cfg, model_cfg)  # now with the architecture the data's action spec gives
        world_model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        scheduler.load_state_dict(saved["scheduler"])
        ckpt.set_rng_state(saved["rng"])
        step = int(saved["step"])
        train_seconds = float(saved.get("train_seconds", 0.0))
    broadcast_parameters(world_model, ctx)
    if cfg.compile:
        world_model.compile_networks()

    logger = None
    if ctx.is_main:
        if ctx.distributed:
            print(
                f"data parallel: {ctx.world_size} ranks, {len(range(0, o.batch_size, ctx.world_size))} samples per rank"
            )
        run_dir.mkdir(parents=True, exist_ok=True)
        if step > 0:  # resumed: the steps after the checkpoint are logged again, each step once
            truncate_scalar_logs(run_dir, step)
        write_text(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
        logger = make_logger(cfg.logger.backend, str(run_dir), cfg.logger.project)
        if logger is not None and step == 0:
            logger.log_hparams(flat_hparams(OmegaConf.to_container(cfg, resolve=True)))

    def save(at_step: int) -> None:
        # every rank checks (the replicas are identical), so that all of them stop together
        bad = ckpt.non_finite({"model": world_model.state_dict(), "optimizer": optimizer.state_dict()})
        if bad:  # a checkpoint is good only when its weights and optimiser moments are finite
            raise TrainingDiverged(
                f"Non-finite values after step {at_step} in {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}; "
                f"not saved"
            )
        if not ctx.is_main:
            return
        state = {
            "model": world_model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "step": at_step,
            "train_seconds": train_seconds,
            "rng": ckpt.rng_state(),
            "config": OmegaConf.to_container(cfg, resolve=True),
            "model_config": model_cfg.to_dict(),
            "world_model": describe(world_model),  # rebuilds the model without the dataset
            "command": command,
        }
        ckpt.save_checkpoint(ckpt_path, state, keep_previous=True)

    bar = None

    def say(line: str, error: bool = False) -> None:
        """Print a line (above the progress bar when there is one) and append it to RUN/train.log."""
        if not ctx.is_main:
            return
        if bar is not None and not error:
            bar.write(line)
        else:
            print(line, file=sys.stderr if error else sys.stdout)
        with open(run_dir / "train.log", "a") as log:
            log.write(line + "\n")

    if ctx.is_main and cfg.progress:
        bar = tqdm(total=total_steps, initial=step, desc=f"train {cfg.env.name}", dynamic_ncols=True)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.precision == "bf16")
    if cfg.precision == "bf16" and not native_bf16(device):
        say(f"warning: this CPU ({torch.backends.cpu.get_cpu_capability()}) has no AVX512-BF16 or AMX, so bf16 "
            "autocast is emulated and trains about 10x slower than fp32; precision=fp32 is faster here")  # fmt: skip
    last_saved = step if cfg.resume else None  # the step of checkpoint.pt

    def last_good(diverged_at: int) -> str:
        """Where the last good checkpoint is after a divergence at ``diverged_at``. The checkpoint
        of that very step holds the weights whose loss is non-finite: it is set aside (as
        checkpoint.bad.pt) and the previous one restored."""
        if last_saved is None or not ctx.is_main:
            return "no checkpoint had been written yet"
        if last_saved < diverged_at:
            return f"the last good checkpoint (step {last_saved}) is kept at {ckpt_path}"
        os.replace(ckpt_path, run_dir / "checkpoint.bad.pt")
        prev = run_dir / ckpt.PREVIOUS
        if not prev.exists():
            return (f"the checkpoint of step {last_saved} gives this loss and there is no earlier one; it was "
                    f"moved to checkpoint.bad.pt. Start again with overwrite=true")  # fmt: skip
        os.replace(prev, ckpt_path)
        good = int(ckpt.load_checkpoint(ckpt_path)["step"])
        return (f"the checkpoint of step {last_saved} gives this loss (moved to checkpoint.bad.pt); the previous "
                f"one, step {good}, is restored at {ckpt_path}")  # fmt: skip

    def check_finite(loss: torch.Tensor) -> None:
        """Stop on a non-finite loss (on every rank at once), naming the last good checkpoint."""
        finite = torch.isfinite(loss.detach()).float()
        if ctx.distributed:
            torch.distributed.all_reduce(finite, op=torch.distributed.ReduceOp.MIN)
        if finite.item() < 1:
            raise TrainingDiverged(f"Non-finite loss ({loss.item()}) at step {step}; stopping. {last_good(step)}.")

    def sync_gradients() -> None:
        # in the dVAE warm start only the dVAE has gradients; the rest must not take Adam steps
        average_gradients(list(world_model.tokenizer.parameters()) if warm else params, ctx)

    warm = False
    world_model.train()
    t_last, samples = time.perf_counter(), 0
    history: list[tuple[int, float]] = []  # (step, total loss) as logged
    codes_split = 0  # dVAE codes split since this process started (optim.split_codes_every)
    t_clock = time.perf_counter()
    try:
        while step < total_steps:
            torch.manual_seed(step_seed(cfg.seed, step))  # the global batch: the same on every rank
            transitions = train_ds.sample_transitions().reshape(-1)
            batch = shard(transitions, ctx).to(device)
            torch.manual_seed(step_seed(cfg.seed, step, stream=1 + ctx.rank))  # this rank's noise
            warm = not cswm and schedule_step(world_model, loss_fn, step, o)  # a dVAE warm start
            out, loss = train_step(
                loss_fn, batch, optimizer, scheduler, dvae_only=warm, grad_clip=o.grad_clip, autocast=autocast,
                check_loss=check_finite, sync=sync_gradients,
            )  # fmt: skip
            if warm and o.split_codes_every > 0 and (step + 1) % o.split_codes_every == 0:
                # on the global batch, the same on every rank, so that the ranks' weights stay equal
                frames = world_model.tokenizer.to_float(transitions["pixels"].to(device))
                codes_split += len(
                    split_dead_codes(world_model.tokenizer.dvae, frames, o.split_codes_max, o.split_codes_min_error)
                )
            step += 1
            samples += o.batch_size

            if ctx.is_main and (step % cfg.logger.every == 0 or step == total_steps):
                now = time.perf_counter()
                rate = samples / (now - t_last)
                t_last, samples = now, 0
                scalars = {f"train/{k}": v.detach().item() for k, v in out.items()}
                scalars.update({"train/loss": loss.detach().item(), "time/samples_per_s": rate})
                if o.split_codes_every > 0 and warm:
                    scalars["train/codes_split"] = float(codes_split)
                if cswm or step > o.dvae_warmup_steps:  # the summary compares losses of the whole model
                    history.append((step, scalars["train/loss"]))
                scalars.update({f"train/lr_{g['name']}": g["lr"] for g in optimizer.param_groups})
                if logger is not None:
                    for name, value in scalars.items():
                        logger.log_scalar(name, value, step=step)
                if bar is not None:
                    shown = {
                        "rec": "reconstruction_mse",
                        "ce_next": "ce_next_tokens",
                        "e_pos": "energy_positive",
                        "e_neg": "energy_negative",
                    }
                    extra = {k: f"{scalars['train/' + v]:.4f}" for k, v in shown.items() if "train/" + v in scalars}
                    bar.set_postfix(loss=f"{scalars['train/loss']:.3f}", **extra, sps=f"{rate:.1f}")
            if bar is not None:
                bar.update(1)
            every = cfg.validation.every
            if every > 0 and ctx.is_main and (step % every == 0 or step == total_steps):
                now = time.perf_counter()
                train_seconds += now - t_clock
                val = validate(loss_fn, val_ds, cfg.validation.batches, device, cfg.seed)
                one_step = evaluate(world_model, val_ds, horizons=[1], pool_size=min(50, val_ds.num_episodes),
                                    ties=cfg.validation.ties, distance=cfg.validation.distance, seed=cfg.seed,
                                    device=device)  # fmt: skip
                val["hits_at_1"], val["mrr"] = one_step["model"][1]["hits_at_1"], one_step["model"][1]["mrr"]
                if "binding" in one_step:  # slot masks against the label maps, on the pool's start frames
                    val.update({k: one_step["binding"][k] for k in ("fg_ari", "mbo", "own_slot_share")})
                curve = sorted(set(cfg.validation.curve_horizons))
                if curve:  # a quality-vs-time curve: the final evaluation's protocol at these horizons
                    ranked = evaluate(world_model, val_ds, horizons=curve, pool_size=cfg.validation.pool_size,
                                      ties=cfg.validation.ties, distance=cfg.validation.distance, seed=cfg.seed,
                                      device=device)  # fmt: skip
                    for h in curve:
                        val[f"hits_at_1_h{h}"] = ranked["model"][h]["hits_at_1"]
                        val[f"copy_hits_at_1_h{h}"] = ranked["copy"][h]["hits_at_1"]
                val["train_minutes"] = train_seconds / 60
                warnings = []
                if not cswm:  # collapse diagnostics: codebook, slot dependence, free-running recall, masks
                    diag = diagnose(world_model, val_ds, seed=cfg.seed, device=device)
                    val.update(diag)
                    warnings = collapse_warnings(diag)
                if logger is not None:
                    for k, v in val.items():
                        logger.log_scalar(f"val/{k}", v, step=step)
                    for tag, video in validation_media(world_model, val_ds).items():  # rollout, slot masks
                        logger.log_video(tag, video, step=step)
                if ctx.is_main:
                    parts = [f"step {step}: val loss {sum(v for k, v in val.items() if k.startswith('loss_')):.4f}"]
                    if "accuracy_next_tokens" in val:
                        parts += [f"next-token accuracy {val['accuracy_next_tokens']:.3f}",
                                  f"reconstruction MSE {val['reconstruction_mse']:.5f}"]  # fmt: skip
                    parts.append(f"1-step HITS@1 {val['hits_at_1']:.2f} / MRR {val['mrr']:.2f}")
                    if "fg_ari" in val:
                        parts.append(f"FG-ARI {val['fg_ari']:.2f} / mBO {val['mbo']:.2f} / "
                                     f"own slots {val['own_slot_share']:.2f}")  # fmt: skip
                    parts += [
                        f"{h}-step HITS@1 {val[f'hits_at_1_h{h}']:.2f} (copy {val[f'copy_hits_at_1_h{h}']:.2f})"
                        for h in curve
                    ]
                    if "slot_gap_next" in val:
                        parts += [f"slot gap {val['slot_gap_next']:.3f}", f"object recall {val['object_recall']:.2f}",
                                  f"changed recall {val['changed_recall']:.2f}"]  # fmt: skip
                    say(", ".join(parts))
                for line in warnings:
                    say(f"warning (step {step}): {line}", error=True)
                t_clock = time.perf_counter()
            if step % cfg.checkpoint.every == 0 or step == total_steps:
                train_seconds += time.perf_counter() - t_clock
                try:
                    save(step)
                except TrainingDiverged as err:
                    raise TrainingDiverged(f"{err}; stopping. {last_good(step + 1)}.") from err
                last_saved = step
                t_clock = time.perf_counter()
    except TrainingDiverged as err:
        if bar is not None:
            bar.close()
        say(f"error: {err}", error=True)
        cleanup()
        sys.exit(1)
    if bar is not None:
        bar.close()
    if ctx.is_main:
        if len(history) > 1:
            (s0, l0), (s1, l1) = history[0], history[-1]
            say(f"loss {l0:.4f} at step {s0} -> {l1:.4f} at step {s1}")
        say(f"done: {step} steps; run folder {run_dir} (config.yaml, train.log, logs/, {ckpt.LATEST})")
        v = cfg.validation
        if v.final_eval and val_ds is not None:
            # Multi-step prediction ranked by HITS@1 / MRR against the copy baseline (docs/design.md).
            result = evaluate(world_model, val_ds, horizons=list(v.horizons), pool_size=v.pool_size, ties=v.ties,
                              distance=v.distance, seed=cfg.seed, device=device)  # fmt: skip
            result["checkpoint"] = checkpoint_identity(run_dir)  # the report belongs to this checkpoint
            if not cswm:
                result["diagnostics"] = diagnose(world_model, val_ds, seed=cfg.seed, device=device)
                for line in collapse_warnings(result["diagnostics"]):
                    say(f"warning: {line}", error=True)
            title = f"{MODEL_NAMES[cfg.model.preset]} on {cfg.env.name}"
            paths = write_evaluation(run_dir, result, world_model, val_ds, title=title)
            say(markdown_table(result, title=title, model_name=MODEL_NAMES[cfg.model.preset]))
            say(f"report: {paths['report']}")
        if cfg.logger.backend == "csv" and figures.available():
            tags = ["train/loss_transition", "train/loss_negative"] if cswm else ["train/loss_reconstruction",
                                                                                  "train/loss_next_tokens"]  # fmt: skip
            tags += ["val/hits_at_1"] if v.every > 0 else []
            # a run that ended in its dVAE warm start logged no token loss: its curves show what it logged
            logged = logged_tags(run_dir)
            tags = [t for t in tags if t in logged]
            if tags:
                say(f"curves: {figures.save_figure(figures.curves_figure([run_dir], tags), run_dir / 'curves.png')}")
    cleanup()


if __name__ == "__main__":
    main()
