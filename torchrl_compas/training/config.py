"""The training recipe's configuration schema (Hydra structured config: unknown keys fail)."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, get_args

from torchrl_compas.baselines import CSWMConfig
from torchrl_compas.config import DYNAMICS_KINDS, SLOT_INITS, COMPASConfig
from torchrl_compas.data.collect import env_options
from torchrl_compas.data.splits import collect_command, split_path, split_seed
from torchrl_compas.envs import DEFAULT_IMAGE_SIZE, ENV_NAMES, check_image_size
from torchrl_compas.envs.trifinger_expert import parse_policy
from torchrl_compas.metrics.evaluate import Distance
from torchrl_compas.metrics.ranking import Ties
from torchrl_compas.training.schedules import LR_SCHEDULES


@dataclass
class EnvConfig:
    name: str = "pong"  # pong | trifinger_push | trifinger_stack | shapes
    data_root: str = "data"  # datasets live in DATA_ROOT/NAME-SIZEpx/SPLIT-EPISODESxSTEPS-seedSEED
    train_episodes: int = 1200
    eval_episodes: int = 1000
    steps: int = 100  # steps per episode
    collect: bool = True  # collect the dataset when it is missing
    workers: int = 2  # collector processes at most (one per 10k frames: small splits collect in one process)
    data_seed: int = (
        0  # collection seeds: train 2*data_seed, eval 2*data_seed+1 (the paper's 0 / 1); not the model seed
    )
    overwrite: bool = False  # collect the splits again even when present (replaces an incomplete or corrupt one)
    action_repeat: int = 1  # TriFinger only: control periods of 0.04 s per action (a frame skip; 1: the paper's)
    policy: str = "random"  # collection policy: random (the paper's) | expert:EPS (Push: scripted expert, EPS random)
    arms: bool = False  # TriFinger only: draw each fingertip's arm from its mount (as CausalWorld shows the fingers)


@dataclass
class ModelConfig:
    preset: str = "paper"  # paper (Tables 5-7) | small (CPU) | tiny | cswm | cswm_soft | cswm_hard
    image_size: int | None = None  # None: the env's paper size (tiny: 32)
    num_slots: int | None = (
        None  # None: the preset's (Pong 5, TriFinger 6; C-SWM objects: Shapes 5, Pong 3, TriFinger 6)
    )
    slot_init: str = "gaussian"  # gaussian (paper) | learned | farthest (seeds from the tokens)
    dynamics: str = "tokens"  # tokens (the paper's transition) | slots (adds and steps with the slot-space head)
    # Where we differ from the paper (README); None: the preset's (ours), the paper's value in brackets
    position_std: float | None = None  # slot-encoder position embedding init std: 1.0 (the public code's) [0.02 before]
    memory_norm: bool | None = None  # LayerNorm over the decoder's slot + action memory: true [false]
    input_mask: float | None = None  # share of teacher-forced decoder inputs hidden in training: 0.0 [0.0]
    parallel_decoder: bool | None = None  # the decoder predicts a frame's tokens at once from the slots: false [false]
    key_position: float | None = None  # weight of positions in slot attention's keys: 1.0 [1.0]
    local_decoder: bool | None = None  # dVAE decoder with 1x1 kernels: each token draws its own patch: false [false]
    fixed_keys: bool | None = None  # slot attention's keys: fixed random codes of the tokens: false [false]
    appearance_keys: bool | None = None  # fixed keys from what each token looks like (dVAE patches): false [-]
    appearance_hue: bool | None = None  # appearance keys see colour by hue, greys of any shade alike: false [-]
    attention_grad: bool | None = None  # the loss's gradient reaches slot attention's weights: true [true]
    mixture_decoder: bool | None = None  # per-slot token decoder mixed by the slot masks: false [false]
    mixture_positions: bool | None = None  # the mixture decoder reads token positions: true [-]
    # C-SWM baselines only (None: the env's C-SWM preset, torchrl_compas.baselines.CSWMConfig)
    encoder: str | None = None  # small | medium | large object extractor
    embedding_dim: int | None = None
    hidden_dim: int | None = None
    sigma: float = 0.5  # energy scale
    hinge: float = 1.0  # margin of the negative term


@dataclass
class OptimConfig:
    batch_size: int = 128  # global batch (split across DDP ranks)
    epochs: float = 150.0  # passes over the train transitions
    max_steps: int | None = None  # when set, overrides epochs
    dvae_lr: float = 3e-4  # no warmup
    lr: float = 1e-4  # slot encoder + transformer + reward head, linear warmup
    warmup_steps: int = 30_000
    tau_start: float = 1.0
    tau_end: float = 0.1
    tau_steps: int = 30_000  # cosine annealing length
    grad_clip: float | None = 1.0  # max gradient norm; None: off
    gumbel_noise: bool = True  # False: deterministic tempered softmax (reproducibility tests)
    reconstruction_coef: float = 1.0
    current_tokens_coef: float = 0.2
    next_tokens_coef: float = 0.8
    reward_coef: float | None = None  # reward head on ("next", "reward"); None: 1 on TriFinger (dense reward), else 0
    slot_dynamics_coef: float = 1.0  # slot-space head (model.dynamics=slots)
    codebook_coef: float = 0.0  # dVAE codebook-usage term (0: off, the paper)
    changed_tokens_weight: float = 1.0  # weight in L_t+1 of the tokens that change from frame t (1: the paper)
    rare_tokens_power: float = 0.0  # L_t and L_t+1 weigh each token by its code's batch share ** -p (0: the paper)
    foreground_weight: float = 1.0  # weight in L_rec of pixels unlike their frame's most common colour (1: the paper)
    slot_decoder_coef: float = 0.0  # per-slot mixture decoder's loss (needs model.mixture_decoder; 0: off, the paper)
    slot_decoder_warmup_steps: int = 0  # after the dVAE warm start, the mixture decoder trains alone for these steps
    codebook_steps: int | None = None  # the codebook term fades out linearly over these steps (None: constant)
    dvae_warmup_steps: int = 0  # the first steps train the dVAE alone (0: the paper, all from step 0)
    allow_dvae_only: bool = False  # a tokenizer-only run: max_steps may end within the dVAE warm start
    freeze_dvae: bool = False  # the dVAE trains in its warm start only, its lr annealed over it (false: the paper)
    split_codes_every: int = 0  # dVAE warm start: unused codes take the worst-drawn cells every N steps (0: off)
    split_codes_max: int = 4  # codes split at most per check
    split_codes_min_error: float = 0.01  # cells drawn better than this (squared error per value) are not split off
    lr_schedule: str = "constant"  # constant after the warmup (the paper) | cosine (decays to 0 at the last step)


@dataclass
class LoggerConfig:
    backend: str = "csv"  # csv | tensorboard | wandb | none
    every: int = 10  # steps between logged training scalars
    project: str = "torchrl_compas"  # wandb project


@dataclass
class CheckpointConfig:
    every: int = 1000  # steps between checkpoints (and one at the end)


@dataclass
class ValidationConfig:
    every: int = 1000  # steps between validations (and one at the end); 0: never
    batches: int = 4  # held-out batches per validation
    final_eval: bool = True  # HITS@1 / MRR report (metrics.json, report.md, figures) at the end
    horizons: list[int] = field(default_factory=lambda: [1, 5, 10])
    pool_size: int | None = None  # ranking pool (None: every eval episode)
    ties: str = "pessimistic"  # pessimistic | optimistic (the public code's rule)
    distance: str = "hungarian"  # hungarian | flat (C-SWM's flattened L2, objects in their own order)
    curve_horizons: list[int] = field(default_factory=list)  # also rank these horizons (full pool) at every validation


@dataclass
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    precision: str = "fp32"  # fp32 | bf16 (autocast)
    compile: bool = False  # torch.compile the dVAE and the transformer
    threads: int | None = None  # torch CPU threads (None: torch's default); 1 per run when runs share the cores
    resume: bool = False  # continue from RUN_DIR/checkpoint.pt
    overwrite: bool = (
        False  # start afresh in a RUN_DIR that holds a run (its checkpoints, logs and reports are deleted)
    )
    run_dir: str = "runs/default"
    progress: bool = True


MODEL_NAMES = {
    "paper": "COMPAS",
    "small": "COMPAS (small)",
    "tiny": "COMPAS (tiny)",
    "cswm": "C-SWM",
    "cswm_soft": "C-SWM soft attention",
    "cswm_hard": "C-SWM hard attention",
}
"""Display names of the model presets (report titles and comparison rows)."""

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")
PRECISIONS = ("fp32", "bf16")


LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
"""The package each optional logger backend needs (each is an extra of the same name)."""


def check_logger_backend(backend: str) -> None:
    """Raise ``ImportError`` naming the extra to install when ``backend`` needs a missing package."""
    package = LOGGER_PACKAGES.get(backend)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ImportError(
            f"logger.backend={backend} needs the {package!r} package, which is not installed: "
            f'pip install -e ".[{backend}]" (or pip install {package}), or pick logger.backend=csv.'
        )


def choices() -> dict[str, tuple[str, ...]]:
    """The allowed values of every fixed-choice setting, from the library's own definitions
    (env names, presets, slot inits, dynamics kinds, schedules, tie rules, distances).

    Examples:
        >>> choices()["validation.ties"], choices()["model.dynamics"]
        (('pessimistic', 'optimistic'), ('tokens', 'slots'))
    """

    return {
        "env.name": ENV_NAMES,
        "model.preset": tuple(MODEL_NAMES),
        "model.slot_init": SLOT_INITS,
        "model.dynamics": DYNAMICS_KINDS,
        "logger.backend": LOGGER_BACKENDS,
        "precision": PRECISIONS,
        "optim.lr_schedule": LR_SCHEDULES,
        "validation.ties": get_args(Ties),
        "validation.distance": get_args(Distance),
    }


def is_cswm(cfg: Any) -> bool:
    """Whether a training config trains a C-SWM baseline."""
    return str(cfg["model"]["preset"]).startswith("cswm")


def check_config(cfg: Any) -> None:
    """Raise ``ValueError`` for a choice outside its set (Hydra checks types and unknown keys)."""
    for dotted, allowed in choices().items():
        value = cfg
        for part in dotted.split("."):
            value = getattr(value, part)
        if value not in allowed:
            raise ValueError(f"{dotted}={value!r} is not one of {allowed}.")

    check_logger_backend(cfg.logger.backend)  # a missing tensorboard/wandb fails now, not after collection
    if cfg.threads is not None and cfg.threads < 1:
        raise ValueError(f"threads must be >= 1 (or null for torch's default); got {cfg.threads}.")
    if cfg.optim.dvae_warmup_steps < 0:
        raise ValueError(f"optim.dvae_warmup_steps must be >= 0; got {cfg.optim.dvae_warmup_steps}.")
    if cfg.optim.split_codes_every < 0 or cfg.optim.split_codes_max < 0 or not cfg.optim.split_codes_min_error >= 0:
        raise ValueError(
            "optim.split_codes_every, optim.split_codes_max and optim.split_codes_min_error must be >= 0; got "
            f"{cfg.optim.split_codes_every}, {cfg.optim.split_codes_max}, {cfg.optim.split_codes_min_error}."
        )
    if cfg.optim.freeze_dvae and cfg.optim.dvae_warmup_steps == 0:
        raise ValueError(
            "optim.freeze_dvae=true freezes the dVAE after its warm start, and optim.dvae_warmup_steps=0 has "
            "none; set optim.dvae_warmup_steps > 0 or optim.freeze_dvae=false."
        )
    if cfg.optim.split_codes_every > 0 and cfg.optim.dvae_warmup_steps == 0:
        raise ValueError(
            f"optim.split_codes_every={cfg.optim.split_codes_every} splits codes in the dVAE warm start, and "
            "optim.dvae_warmup_steps=0 has none; set optim.dvae_warmup_steps > 0 or optim.split_codes_every=0."
        )
    o = cfg.optim
    for name, rate in (("optim.lr", o.lr), ("optim.dvae_lr", o.dvae_lr)):
        if not (math.isfinite(rate) and rate >= 0):  # 0 is allowed: a group that does not learn
            raise ValueError(f"{name} must be a finite number >= 0; got {rate}: a negative rate trains uphill.")
    if o.grad_clip is not None and not (math.isfinite(o.grad_clip) and o.grad_clip > 0):
        raise ValueError(
            f"optim.grad_clip must be > 0 (the largest gradient norm) or null to turn clipping off; got {o.grad_clip}."
        )
    if o.max_steps is None and not (math.isfinite(o.epochs) and o.epochs > 0):
        raise ValueError(f"optim.epochs must be > 0 when optim.max_steps is null; got {o.epochs}.")
    if o.warmup_steps < 0 or o.slot_decoder_warmup_steps < 0:
        raise ValueError(
            "optim.warmup_steps and optim.slot_decoder_warmup_steps must be >= 0; got "
            f"{o.warmup_steps}, {o.slot_decoder_warmup_steps}."
        )
    if cfg.optim.batch_size < 1:
        raise ValueError(f"optim.batch_size must be >= 1; got {cfg.optim.batch_size}.")
    o = cfg.optim
    floats = {f.name: getattr(o, f.name) for f in fields(OptimConfig)}
    floats.update({f"model.{f.name}": getattr(cfg.model, f.name) for f in fields(ModelConfig)})
    floats = {k: v for k, v in floats.items() if isinstance(v, float)}
    bad = {k: v for k, v in floats.items() if not math.isfinite(v)}
    if bad:  # inf or nan anywhere makes a run meaningless (optim.epochs is checked above)
        names = ", ".join(f"{k if k.startswith('model.') else 'optim.' + k}={v}" for k, v in bad.items())
        raise ValueError(f"{names}: every number of the config must be finite.")
    coefs = [k for k in floats if k.endswith("_coef") and floats[k] < 0]
    if coefs:
        raise ValueError(f"{', '.join(f'optim.{k}={floats[k]}' for k in coefs)}: loss coefficients must be >= 0.")
    if not (o.tau_start > 0 and o.tau_end > 0) or o.tau_steps < 1:
        raise ValueError(
            f"the Gumbel temperature schedule needs optim.tau_start > 0, optim.tau_end > 0 and "
            f"optim.tau_steps >= 1; got {o.tau_start}, {o.tau_end}, {o.tau_steps}."
        )
    # everything the run would only trip over later: checked before any data or training
    lower_bounds = (
        ("checkpoint.every", cfg.checkpoint.every, 1),
        ("logger.every", cfg.logger.every, 1),
        ("validation.every", cfg.validation.every, 0),
        ("validation.batches", cfg.validation.batches, 1),
        ("env.steps", cfg.env.steps, 2),
        ("env.train_episodes", cfg.env.train_episodes, 1),
        ("env.eval_episodes", cfg.env.eval_episodes, 1),
        ("env.workers", cfg.env.workers, 1),
        ("env.data_seed", cfg.env.data_seed, 0),
        ("env.action_repeat", cfg.env.action_repeat, 1),
    )
    for dotted, value, low in lower_bounds:
        if value < low:
            raise ValueError(f"{dotted} must be >= {low}; got {value}.")
    if cfg.env.action_repeat != 1 and not cfg.env.name.startswith("trifinger"):
        raise ValueError(
            f"env.action_repeat={cfg.env.action_repeat} is TriFinger's (control periods per action); "
            f"{cfg.env.name!r} sets its frame skip itself: leave env.action_repeat=1."
        )

    if cfg.env.get("arms", False) and not cfg.env.name.startswith("trifinger"):
        raise ValueError(f"env.arms=true draws TriFinger's arms; {cfg.env.name!r} has none: leave env.arms=false.")
    parse_policy(cfg.env.policy, cfg.env.name)
    if cfg.optim.max_steps is not None and cfg.optim.max_steps < 1:
        raise ValueError(f"optim.max_steps must be >= 1 (or null: optim.epochs decides); got {cfg.optim.max_steps}.")
    if cfg.optim.max_steps is not None:
        check_phases(cfg.optim, int(cfg.optim.max_steps), cswm=is_cswm(cfg))
    if cfg.model.num_slots is not None and cfg.model.num_slots < 1:
        raise ValueError(f"model.num_slots must be >= 1 (or null for the preset's); got {cfg.model.num_slots}.")
    v, steps = cfg.validation, cfg.env.steps
    for name, horizons in (
        ("validation.horizons", list(v.horizons)),
        ("validation.curve_horizons", list(v.curve_horizons)),
    ):
        bad = [h for h in horizons if not 1 <= h < steps]
        if bad or (name == "validation.horizons" and v.final_eval and not horizons):
            raise ValueError(
                f"{name}={horizons}: every horizon must lie in [1, env.steps) = [1, {steps}) (bad: {bad})."
            )
    if v.pool_size is not None and not 1 <= v.pool_size <= cfg.env.eval_episodes:
        raise ValueError(
            f"validation.pool_size={v.pool_size} must lie in [1, env.eval_episodes={cfg.env.eval_episodes}] "
            f"(or null: every eval episode)."
        )
    # the model's own checks (sizes, slots, widths) and the env's frame size, before collection

    check_image_size(cfg.env.name, image_size(cfg))
    cswm_config(cfg) if is_cswm(cfg) else model_config(cfg)


def check_phases(optim: Any, total_steps: int, *, cswm: bool = False) -> None:
    """Raise ``ValueError`` when a COMPAS run of ``total_steps`` steps ends within its dVAE warm start
    (``optim.dvae_warmup_steps``): the slot encoder and transformer would never train, and the run's
    report would rank an untrained model. ``optim.allow_dvae_only=true`` asks for such a run (a
    tokenizer alone). C-SWM has no dVAE, so its runs pass."""
    if cswm or optim.allow_dvae_only or total_steps > optim.dvae_warmup_steps:
        return
    raise ValueError(
        f"the run's {total_steps} steps (optim.max_steps, or optim.epochs over the train split) end within the "
        f"dVAE warm start, optim.dvae_warmup_steps={optim.dvae_warmup_steps}: the slot encoder and transformer "
        f"would never train. Set optim.max_steps above {optim.dvae_warmup_steps}, lower optim.dvae_warmup_steps, "
        f"or set optim.allow_dvae_only=true to train the dVAE alone on purpose."
    )


def image_size(cfg: Any) -> int:
    """Frame side of this run: the model's, else the env's paper size (tiny: 32)."""

    model, env = cfg["model"], cfg["env"]
    if model["image_size"] is not None:
        return int(model["image_size"])
    if model["preset"] == "tiny":
        return 32
    if model["preset"] == "small" and env["name"] == "shapes":
        return 20  # one 4x4 token per grid cell
    return DEFAULT_IMAGE_SIZE[env["name"]]


FRAMES_PER_WORKER = 10_000
"""Collection frames per worker process: starting a second worker costs ~3.5 s on our 2-vCPU Xeon,
so below ~10k frames one process is faster (2D Shapes 10k frames: 4.1 s with 1, 6.7 s with 2;
50k: 21.6 s and 17.0 s; Pong 4k: 5.9 s and 7.6 s)."""


def collection_workers(requested: int, frames: int) -> int:
    """Worker processes for collecting ``frames`` frames: ``env.workers`` at most, one per
    :data:`FRAMES_PER_WORKER` frames, at least one.

    Examples:
        >>> collection_workers(2, 40), collection_workers(2, 4_000), collection_workers(2, 100_000)
        (1, 1, 2)
    """
    return max(1, min(int(requested), int(frames) // FRAMES_PER_WORKER))


def split_spec(cfg: Any, split: str) -> dict[str, int]:
    """``{"episodes", "steps", "seed"}`` of a training config's ``"train"`` or ``"eval"`` split:
    what its folder is named after and its ``metadata.json`` must say."""
    env = cfg["env"]
    episodes = env["train_episodes"] if split == "train" else env["eval_episodes"]
    return {"episodes": episodes, "steps": env["steps"], "seed": split_seed(split, int(env.get("data_seed", 0)))}


def dataset_path(cfg: Any, split: str):
    """The folder of a training config's split: :func:`~torchrl_compas.data.splits.split_path`
    (``DATA_ROOT/ENV-SIZEpx/SPLIT-EPISODESxSTEPS-seedSEED``), the folder recipes/collect.py writes."""
    env = cfg["env"]
    return split_path(env["data_root"], env["name"], split, image_size=image_size(cfg), **split_spec(cfg, split),
                      **collection_options(cfg))  # fmt: skip


def check_split(cfg: Any, split: str, metadata: dict[str, Any], path) -> None:
    """Refuse a dataset whose ``metadata.json`` does not describe the split the config names: other
    episodes (another seed or worker count), fewer or more of them, other lengths, another env,
    image size, policy or action repeat, stored under the folder name :func:`dataset_path` gives (a
    copied or edited folder, or a split collected with other ``--workers``)."""
    options = collection_options(cfg)
    want = {**split_spec(cfg, split), "env": cfg["env"]["name"], "image_size": image_size(cfg),
            "policy": options["policy"], "env_kwargs": env_kwargs(cfg)}  # fmt: skip
    workers = split_workers(cfg, split)
    if workers is not None and "workers" in metadata:  # TorchRL's workers draw their own episodes
        want["workers"] = workers
    got = {**metadata, "env_kwargs": metadata.get("env_kwargs") or {}}  # collections before env_kwargs: none
    differ = [f"{k} {got.get(k)!r} (the config wants {v!r})" for k, v in want.items() if got.get(k) != v]
    if differ:
        raise ValueError(
            f"The {split} split at {str(path)!r} is not the one its name and the config say: its metadata.json has "
            f"{'; '.join(differ)}. Collect it again ({collect_hint(cfg, split)} --overwrite) or point env.data_root "
            "at the right data."
        )


def split_workers(cfg: Any, split: str) -> int | None:
    """The collector processes a config's split is collected with (:func:`collection_workers` of
    ``env.workers``; one for a scripted policy), or None for a config without ``env.workers``. The
    episodes depend on it (each worker seeds its own env), so it is part of what a split is."""
    env = cfg["env"]
    if env.get("workers") is None:
        return None
    if collection_options(cfg)["policy"] != "random":
        return 1
    spec = split_spec(cfg, split)
    return collection_workers(int(env["workers"]), spec["episodes"] * spec["steps"])


def collect_hint(cfg: Any, split: str) -> str:
    """The recipes/collect.py command that writes :func:`dataset_path`'s folder."""

    env = cfg["env"]
    episodes = split_spec(cfg, split)["episodes"]
    return collect_command(env["data_root"], env["name"], split, image_size=image_size(cfg), episodes=episodes,
                           steps=env["steps"], data_seed=int(env.get("data_seed", 0)),
                           workers=split_workers(cfg, split), **collection_options(cfg))  # fmt: skip


def collection_options(cfg: Any) -> dict[str, Any]:
    """``action_repeat``, ``policy`` and ``arms`` of a config's env (defaults for configs from
    before them)."""
    env = cfg["env"]
    return {"action_repeat": int(env.get("action_repeat", 1)), "policy": str(env.get("policy", "random")),
            "arms": bool(env.get("arms", False))}  # fmt: skip


def env_kwargs(cfg: Any) -> dict[str, Any]:
    """The env-constructor arguments a config's data was collected with (and its real env needs):
    ``{"action_repeat": N}`` when N is not 1, ``{"arms": True}`` with drawn arms, else none."""
    options = collection_options(cfg)
    return env_options(options["action_repeat"], options["arms"])


def cswm_config(cfg: Any):
    """The :class:`~torchrl_compas.baselines.CSWMConfig` of a training config: the env's C-SWM
    preset (Shapes: small encoder with per-object actions; Pong: medium; TriFinger: medium at
    96 px), the preset's action attention, and the model overrides."""

    model, env = cfg["model"], cfg["env"]
    name = env["name"]
    if name == "shapes":
        base = CSWMConfig.shapes()
    elif name.startswith("trifinger"):
        base = CSWMConfig.trifinger()
    else:
        base = CSWMConfig.pong()
    attention = {"cswm": "none", "cswm_soft": "soft", "cswm_hard": "hard"}[model["preset"]]
    overrides: dict[str, Any] = {"image_size": image_size(cfg), "action_attention": attention}
    if attention != "none":
        overrides["action_binding"] = "copy"  # the attention binds the whole action
    for key, field_name in (("num_slots", "num_objects"), ("encoder", "encoder"), ("embedding_dim", "embedding_dim"),
                            ("hidden_dim", "hidden_dim"), ("sigma", "sigma"), ("hinge", "hinge")):  # fmt: skip
        if model[key] is not None:
            overrides[field_name] = model[key]
    return CSWMConfig(**{**base.to_dict(), **overrides})


def reward_coef(cfg: Any) -> float:
    """Weight of the reward loss: ``optim.reward_coef``, else 1 on TriFinger (dense reward) and 0
    elsewhere (Pong's reward is sparse, Shapes has none)."""
    value = cfg["optim"]["reward_coef"]
    if value is not None:
        return float(value)
    return 1.0 if cfg["env"]["name"].startswith("trifinger") else 0.0


SLOT_OVERRIDES = {
    "position_std": float,
    "key_position": float,
    "fixed_keys": bool,
    "appearance_keys": bool,
    "appearance_hue": bool,
    "attention_grad": bool,
    "mixture_positions": bool,
    "mixture_decoder": bool,
}
"""The ``model.*`` fields that, when set (not None), override the preset's SlotEncoderConfig field
of the same name, with the type each is converted to."""


def model_config(cfg: Any) -> COMPASConfig:
    """The :class:`COMPASConfig` of a training config: the preset, then the model overrides,
    each applied with ``dataclasses.replace`` so that every component checks itself again."""
    size = image_size(cfg)
    if cfg.model.preset == "tiny":
        base = COMPASConfig.tiny()
        base = replace(base, tokenizer=replace(base.tokenizer, vocab_size=64, hidden=32))
    elif cfg.model.preset == "small":
        base = COMPASConfig.small(image_size=size)
    elif cfg.env.name.startswith("trifinger"):
        base = COMPASConfig.paper_trifinger()
    else:
        base = COMPASConfig.paper_pong()
    m = cfg.model
    slot_changes: dict[str, Any] = {
        "num_slots": base.slots.num_slots if m.num_slots is None else m.num_slots,
        "init": m.slot_init,
    }
    slot_changes.update({k: kind(m[k]) for k, kind in SLOT_OVERRIDES.items() if m[k] is not None})
    decoder_changes = {k: m[k] for k in ("memory_norm", "input_mask") if m[k] is not None}
    if m.parallel_decoder is not None:
        decoder_changes["parallel"] = bool(m.parallel_decoder)
    tokenizer_changes = {} if m.local_decoder is None else {"local_decoder": bool(m.local_decoder)}
    return replace(
        base,
        tokenizer=replace(base.tokenizer, image_size=size, **tokenizer_changes),
        slots=replace(base.slots, **slot_changes),
        transformer=replace(base.transformer, **decoder_changes),
        dynamics=replace(base.dynamics, kind=m.dynamics),
        seed=cfg.seed,
    )
