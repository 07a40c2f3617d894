"""Training settings (``TrainConfig``), a run's whole configuration (``RunConfig`` = model + train), the
presets, and ``resolve_config`` that turns a preset name, a TOML file or an object into a RunConfig.

A TOML config has an optional ``preset = "small"`` (the base, default ``small``), a ``[model]`` table
(``pctp_sumo.model.ModelConfig`` keys) and a ``[train]`` table (``TrainConfig`` keys); each table
overrides the preset's values key by key, and an unknown key anywhere is a ``PctpError`` naming it.

Units: ``lr`` per step of AdamW; epochs are passes over the train split; ``batch_size`` is the total
over all DDP processes (each takes ``batch_size // world_size`` scenes), so that one and two
processes follow the same schedule.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, get_args

from pctp_sumo.config import check_seed, check_workers, load_dataclass, read_toml, to_dict
from pctp_sumo.constants import AV2_HISTORY_STEPS
from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS as MODEL_PRESETS
from pctp_sumo.model import ModelConfig
from pctp_sumo.overrides import Override
from pctp_sumo.training.schedule import SCHEDULES, ScheduleKind, cooldown_steps, wsd_problem

LOADER_WORKERS_CUDA: Final = 2  # train.num_workers = -1 on CUDA: batches collated beside the step

Precision = Literal["auto", "fp32", "bf16", "fp16"]
PRECISIONS: tuple[str, ...] = get_args(Precision)
LossBalanceKind = Literal["fixed", "grad_norm"]
LOSS_BALANCES: tuple[str, ...] = get_args(LossBalanceKind)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and data settings of one run (defaults = QCNet's: AdamW 5e-4, wd 1e-4, 64 epochs,
    total batch 32, cosine schedule without warm-up)."""

    epochs: int = 64
    batch_size: int = 32  # scenes per optimizer step, summed over DDP processes
    lr: float = 5e-4
    weight_decay: float = 1e-4  # on Linear/GRU weights only (not biases, norms, embeddings)
    warmup_steps: int = 0  # linear warm-up, then the schedule
    # "cosine": to 0 over the remaining steps of ``epochs``. "wsd": constant after the warm-up, with a
    # cool-down branch (1 − sqrt shape, to 0) from each step of ``cooldowns``, each
    # ``cooldown_fraction`` of its step count long, in its own run folder <out>/cooldown-<step>/
    # (pctp_sumo.training.schedule). With "wsd", ``epochs`` is not used: the constant phase runs to
    # the last of ``cooldowns``, and ``steps_per_epoch`` must divide every branch point and length.
    schedule: ScheduleKind = "cosine"
    cooldowns: tuple[int, ...] = ()
    cooldown_fraction: float = 0.2
    # Set by the trainer in a branch's own config.json: the step it branched at (0: not a branch).
    branch_step: int = 0
    # > 0: also keep an exponential moving average of the weights with this decay per optimizer step
    # (e.g. 0.999); val, best.pt and every scoring use the average in place of the raw weights.
    ema: float = 0.0
    grad_clip: float = 0.0  # max global gradient norm; 0 = off (QCNet has none)
    # q in (0, 1): clip instead at the q-quantile of the global gradient norms of all steps so far, this
    # one included (AutoClip, Seetharaman et al. 2020), so that clipping cuts the spikes of the run's
    # own norm scale, whatever the horizon and loss weights make it; grad_clip is then not used.
    grad_clip_quantile: float = 0.0
    seed: int = 2023
    horizon: int | None = None  # future 0.1 s steps; None = all recorded (a run writes back its own)
    num_history: int = AV2_HISTORY_STEPS  # observed steps; the feature cache is per history length
    val_split: str = "val"
    val_batch_size: int = 32
    val_every: int = 1  # epochs between val evaluations (the last epoch is always evaluated)
    # 0: an epoch is one pass over the train split. N > 0: an epoch is N optimizer steps on the
    # first N batches of that epoch's shuffle, so val (and the resumable checkpoint) come every N
    # steps whatever the split's size -- learning curves with a point every N steps.
    steps_per_epoch: int = 0
    # DataLoader worker processes per training process; -1: LOADER_WORKERS_CUDA on CUDA, 0 on the CPU
    # (where the workers would take cores from the step). The batches and the numbers do not depend
    # on it.
    num_workers: int = -1
    pin_memory: bool = True  # on CUDA: batches in page-locked memory, copied to the card asynchronously
    # 0: the run is ``epochs`` epochs. N > 0: the run is N optimizer steps whatever ``epochs`` says
    # (the last epoch may be partial; it is evaluated like a whole one); the schedule spans N steps.
    steps: int = 0
    # A resumable ``last.pt`` every N optimizer steps (also mid-epoch), besides the one at each
    # epoch's end; 0: at epoch ends only. Resuming from any of them continues as if never stopped.
    checkpoint_every: int = 500
    cache_workers: int = 0  # feature-building processes (0 = CPU count)
    threads: int = 0  # torch intra-op threads per process (0 = CPU count // processes)
    # Autocast dtype of the forward pass; weights, optimizer state and the loss stay float32. "bf16"
    # runs on CPU and CUDA; "fp16" on CUDA only, with a gradient scaler. "auto": bf16 where matmuls
    # have native bf16 (a CUDA card with bf16, a CPU with AMX), fp32 elsewhere (without AMX the CPU
    # emulates bf16 and the step is slower; training.precision.resolve_precision has the measurements).
    precision: Precision = "fp32"
    # CUDA only: let float32 matmuls and cuDNN (the GRU) use TF32 tensor cores (10 mantissa bits, on
    # Ampere and later), for fp32 runs and for what autocast leaves in float32. False: IEEE float32
    # everywhere (PyTorch's own default has cuDNN on TF32); pctp_sumo.training.tf32.
    tf32: bool = False
    compile: bool = False  # torch.compile the model (dynamic shapes); eager with a log line if it cannot
    # Keep memory a step frees for the next step (glibc malloc: no mmap for large blocks, trim above 2
    # GiB; pctp_sumo.training.memory): no page faults on every step's large tensors, for a higher peak
    # resident size; process-wide from the run's start on. False: the C library's defaults.
    keep_freed_memory: bool = True
    # Tensors of 2 MiB and more on transparent huge pages (PyTorch's THP_MEM_ALLOC_ENABLE; the same
    # module): fewer page faults and TLB misses. False: 4 KiB pages.
    huge_pages: bool = True
    # "fixed": the loss terms at their ModelConfig weights. "grad_norm": each term's weight also times a
    # multiplier that equalises the terms' gradients on the encoder, re-measured every balance_every
    # steps (pctp_sumo.training.balance).
    loss_balance: LossBalanceKind = "fixed"
    balance_every: int = 50

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "val_batch_size", "val_every", "num_history", "balance_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"train.{name} must be at least 1, got {getattr(self, name)}")
        if self.num_workers < -1:
            raise ValueError(f"train.num_workers must be -1 (auto) or more, got {self.num_workers}")
        for name in (
            "cache_workers",
            "threads",
            "warmup_steps",
            "steps_per_epoch",
            "steps",
            "checkpoint_every",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"train.{name} must not be negative, got {getattr(self, name)}")
        if self.checkpoint_every < 0:
            raise ValueError(f"train.checkpoint_every must not be negative, got {self.checkpoint_every}")
        if self.lr <= 0 or self.weight_decay < 0 or self.grad_clip < 0:
            raise ValueError("train.lr must be positive, weight_decay and grad_clip not negative")
        if self.precision not in PRECISIONS:
            raise ValueError(
                f"train.precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        if not 0.0 <= self.grad_clip_quantile < 1.0:
            raise ValueError(
                "train.grad_clip_quantile must be in [0, 1) (0 = clip at grad_clip), "
                f"got {self.grad_clip_quantile}"
            )
        if self.loss_balance not in LOSS_BALANCES:
            raise ValueError(
                f"train.loss_balance must be one of {', '.join(LOSS_BALANCES)}, got {self.loss_balance!r}"
            )
        check_seed("train.seed", self.seed)
        check_workers("train.num_workers", self.num_workers, low=-1)
        for name in ("cache_workers", "threads"):
            check_workers(f"train.{name}", getattr(self, name))
        if self.schedule not in SCHEDULES:
            raise ValueError(f"train.schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if self.schedule == "wsd":
            problem = wsd_problem(
                self.cooldowns,
                self.cooldown_fraction,
                self.warmup_steps,
                self.steps_per_epoch,
                self.branch_step,
            )
            if problem:
                raise ValueError(problem)
            if self.steps:
                raise ValueError(
                    "train.steps is not used with schedule = 'wsd' (train.cooldowns sets the length)"
                )
        elif self.cooldowns or self.branch_step:
            raise ValueError("train.cooldowns and train.branch_step are only for schedule = 'wsd'")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"train.ema must be in [0, 1) (0 = off), got {self.ema}")
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"train.horizon must be at least 1 step, got {self.horizon}")

    @property
    def wsd_end(self) -> int:
        """With "wsd", the step the run ends at: the last branch point for the trunk, the end of its
        cool-down for a branch."""
        if self.branch_step:
            return self.branch_step + cooldown_steps(self.branch_step, self.cooldown_fraction)
        return self.cooldowns[-1] if self.cooldowns else 0


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs besides the data path: written to ``RUN/config.json``."""

    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    preset: str = "custom"  # the preset it started from, for the record


TRAIN_PRESETS: dict[str, TrainConfig] = {
    # seconds on the test fixtures
    "tiny": TrainConfig(epochs=2, batch_size=4, lr=2e-3, val_batch_size=8, cache_workers=1, threads=1),
    # Batch 4 at lr 1.5e-3: the training-settings grid's pick for both PCTP and the QCNet-style decoder
    # (eval/reports/tuning: batch 4 or 16 at lr 1.5e-3 or 3e-3, 2,000 long12s train scenes seen, 6 s,
    # 2 seeds, scored on long12s's dev split), and the horizon study's settings. Warm-up and clipping at
    # 5 keep the rate stable. 30 epochs of ~400 train scenes are 3,000 steps: at the grid's 1.1 s per
    # PCTP step at 6 s (one thread, two cells side by side, val included) about 56 min per run.
    # threads = 0: the whole machine (2 intra-op threads on 2 cores); a sweep running cells side by
    # side sets train.threads per cell.
    "small": TrainConfig(epochs=30, batch_size=4, lr=1.5e-3, warmup_steps=50, grad_clip=5.0),
    "paper": TrainConfig(),
}
PRESET_NAMES = tuple(TRAIN_PRESETS)


def preset(name: str) -> RunConfig:
    if name not in TRAIN_PRESETS or name not in MODEL_PRESETS:
        raise PctpError(f"unknown preset {name!r}; known presets: {', '.join(PRESET_NAMES)}")
    return RunConfig(model=MODEL_PRESETS[name], train=TRAIN_PRESETS[name], preset=name)


def _override(base: RunConfig, data: dict[str, Any], source: str) -> RunConfig:
    unknown = sorted(set(data) - {"preset", "model", "train"})
    if unknown:
        raise PctpError(f"{source}: unknown key {unknown[0]!r}; known keys: model, preset, train")
    for table in ("model", "train"):
        if table in data and not isinstance(data[table], dict):
            raise PctpError(f"{source}: [{table}] must be a table")
    model = load_dataclass(ModelConfig, {**to_dict(base.model), **data.get("model", {})}, source, "model")
    train = load_dataclass(TrainConfig, {**to_dict(base.train), **data.get("train", {})}, source, "train")
    return RunConfig(model=model, train=train, preset=base.preset)


def resolve_config(
    config: str | Path | RunConfig | dict[str, Any],
    horizon: int | None = None,
    seed: int | None = None,
    overrides: Sequence[Override] = (),
    source: str = "<config>",
) -> RunConfig:
    """A preset name, a TOML path, a RunConfig or a dict (the TOML's content, named ``source`` in
    errors) → RunConfig, with the command line's ``--set`` overrides (each checked as a TOML key
    would be, its errors naming it) and then its ``horizon``/``seed`` applied on top."""
    if isinstance(config, RunConfig):
        run = config
    elif isinstance(config, dict):
        base = preset(config.get("preset", "small"))
        run = _override(base, config, source)
    elif isinstance(config, str) and config in TRAIN_PRESETS:
        run = preset(config)
    else:
        path = Path(config)
        if path.suffix != ".toml" and not path.exists():
            raise PctpError(
                f"config {str(config)!r}: neither a preset ({', '.join(PRESET_NAMES)}) nor a TOML file"
            )
        data = read_toml(path)
        name = data.get("preset", "small")
        if not isinstance(name, str):
            raise PctpError(f"{path}: preset must be a string")
        run = _override(preset(name), data, str(path))
    for o in overrides:
        if o.path[0] == "preset":
            raise PctpError(f"{o.source}: the preset is chosen with --config NAME, not --set")
        run = _override(run, o.as_table(), o.source)
    changes = {}
    if horizon is not None:
        changes["horizon"] = horizon
    if seed is not None:
        changes["seed"] = seed
    if changes:
        try:
            run = dataclasses.replace(run, train=dataclasses.replace(run.train, **changes))
        except ValueError as e:
            raise PctpError(str(e)) from None
    return run


# Settings a resumed run may change: how long it runs (a finished run extended to more epochs or
# steps), how often it is checkpointed and evaluated, and how it is fed; none changes a step's numbers.
RESUME_FREE: Final = (
    "epochs",
    "steps",
    "checkpoint_every",
    "val_every",
    "num_workers",
    "pin_memory",
    "cache_workers",
    "threads",
)


# The settings ``eval --set`` may give: how predictions are batched and computed, not the model.
EVAL_FREE: Final = ("val_batch_size", "threads")


def eval_settings(saved: RunConfig, overrides: Sequence[Override]) -> TrainConfig:
    """A trained run's train settings with ``eval``'s overrides applied (each checked as a TOML key
    would be); an override of anything the trained model depends on is a PctpError naming it."""
    for o in overrides:
        resolve_config(saved, overrides=[o])  # unknown keys and bad values, named
        if o.path[0] != "train" or len(o.path) != 2 or o.path[1] not in EVAL_FREE:
            raise PctpError(
                f"{o.source}: eval scores the trained model as it is; only "
                f"{', '.join('train.' + k for k in EVAL_FREE)} can be set"
            )
    return resolve_config(saved, overrides=overrides).train


def total_steps(t: TrainConfig, steps_per_epoch: int) -> int:
    """Optimizer steps of the whole run: ``train.steps`` if set, else epochs × steps per epoch; with
    ``schedule = "wsd"``, ``TrainConfig.wsd_end``."""
    if t.schedule == "wsd":
        return t.wsd_end
    return t.steps or t.epochs * steps_per_epoch


def num_epochs(t: TrainConfig, steps_per_epoch: int) -> int:
    """Epochs the run passes through (the last one partial when ``train.steps`` cuts it)."""
    return -(-total_steps(t, steps_per_epoch) // steps_per_epoch)


# Model settings added after runs were made, whose default does something else than those runs did:
# a config.json without the key reads as the value that reproduces the run. A new setting whose
# default changes what existing runs did must be added here; otherwise resuming an older run, or a
# sweep reusing an older cell, would silently train or count it under the new behaviour.
LEGACY_MODEL_VALUES: dict[str, Any] = {
    "nll_scale_power": 0.0,  # the plain Laplace NLL, the default before the β-NLL
    "pivot_context": "agent",  # agent-centred decoder graphs, the only kind before pivot context
}


def run_config_from_dict(data: dict[str, Any], source: str) -> RunConfig:
    """Inverse of ``to_dict(run_config)`` (reading ``config.json``); model settings the record lacks
    take their ``LEGACY_MODEL_VALUES``."""
    if isinstance(data.get("model"), dict):
        data = {**data, "model": {**LEGACY_MODEL_VALUES, **data["model"]}}
    return load_dataclass(RunConfig, data, source)


# Settings that decide how a run is executed, never its numbers (batches and their order do not depend
# on them): a run may resume, and a sweep cell be reused, under other values.
_EXECUTION_ONLY: Final = frozenset(
    {
        ("train", "num_workers"),
        ("train", "pin_memory"),
        ("train", "cache_workers"),
        ("train", "checkpoint_every"),
    }
)


def config_changes(
    saved: RunConfig,
    config: str | Path | RunConfig | dict[str, Any],
    seed: int | None,
    overrides: Sequence[Override] = (),
    free: Sequence[str] = (),
) -> str:
    """How ``config`` (resolved with ``overrides`` and ``seed``, at ``saved``'s horizon) differs from
    a run's saved config: 'table.key saved → given' for up to three model/train settings, '' if none;
    the train settings named in ``free`` are not compared."""
    given = resolve_config(config, seed=seed, overrides=overrides)
    given = dataclasses.replace(given, train=dataclasses.replace(given.train, horizon=saved.train.horizon))
    a, b = to_dict(saved), to_dict(given)
    diff = [
        f"{table}.{key} {a[table][key]!r} → {b[table].get(key)!r}"
        for table in ("model", "train")
        for key in a[table]
        if a[table][key] != b[table].get(key)
        and (table, key) not in _EXECUTION_ONLY
        and not (table == "train" and key in free)
    ]
    return "; ".join(diff[:3]) + ("; …" if len(diff) > 3 else "")


def loader_workers(t: TrainConfig, device_type: str) -> int:
    """DataLoader workers for ``t`` on a device of ``device_type`` (``num_workers = -1``: auto)."""
    if t.num_workers >= 0:
        return t.num_workers
    return LOADER_WORKERS_CUDA if device_type == "cuda" else 0


def resumed_config(
    saved: RunConfig,
    config: str | Path | RunConfig | dict[str, Any] | None,
    seed: int | None,
    overrides: Sequence[Override],
    source: str,
) -> RunConfig:
    """The config a resumed run continues under: the saved one, with the ``RESUME_FREE`` train
    settings taken from ``config`` and ``overrides`` (e.g. ``--epochs 4`` extends a finished run).
    Any other difference is a PctpError naming it (``source`` is the run's config.json)."""
    base = saved if config is None else config
    diff = config_changes(saved, base, seed, overrides, free=RESUME_FREE)
    if diff:
        what = "a --config that differs" if config is not None else "settings that differ"
        raise PctpError(
            f"{source}: --resume with {what} from the run's ({diff}); on resume only "
            "train.epochs or train.steps (to extend it) and its checkpoint, val and worker settings may "
            "change; leave the rest out to continue as saved, or use a new --out"
        )
    given = resolve_config(base, seed=seed, overrides=overrides).train
    free = {k: getattr(given, k) for k in RESUME_FREE}
    try:
        return dataclasses.replace(saved, train=dataclasses.replace(saved.train, **free))
    except ValueError as e:
        raise PctpError(f"{source}: {e}") from None
