"""``train``: one readable training loop (nanoGPT-style) for every method.

Per epoch: a seeded shuffle of the train split (``DistributedSampler`` with ``set_epoch``, also for one
process, so the order depends only on seed and epoch), AdamW steps on ``model.loss`` under a per-step
cosine schedule, then the val split's AV2 metrics on the focal agents (rank 0), a row in ``log.csv``,
and atomic ``last.pt`` / ``best.pt`` (lowest val ``brier_minFDE_6``). ``resume=True`` restores model,
optimizer, scheduler, RNG and log from ``last.pt`` and goes on at the next epoch, so the curve is the
one an uninterrupted run draws. A non-finite loss stops the run with a ``PctpError`` naming the epoch
and step; ``last.pt``/``best.pt`` from the last finished epoch stay as they were.

Methods with no weights (``cv``) are evaluated once and checkpointed, not fitted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import itertools
import logging
import math
import os
import platform
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from pctp_sumo import __version__
from pctp_sumo.config import to_dict
from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import SceneCache, open_split
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import writable_dir
from pctp_sumo.metrics import compute_metrics
from pctp_sumo.metrics.av2 import check_predictions
from pctp_sumo.training import distributed as D
from pctp_sumo.training.balance import LossBalance, encoder_grads
from pctp_sumo.training.checkpoint import (
    BEST,
    LAST,
    load_checkpoint,
    save_checkpoint,
    write_json,
    write_log_csv,
)
from pctp_sumo.training.config import PRECISIONS, RunConfig, TrainConfig, config_changes, resolve_config
from pctp_sumo.training.memory import keep_freed_memory, use_huge_pages
from pctp_sumo.training.predict import collect_predictions
from pctp_sumo.training.runinfo import read_run_info

BEST_METRIC = "brier_minFDE_6"
_DECAY_MODULES = (torch.nn.Linear, torch.nn.GRU, torch.nn.LSTM, torch.nn.RNN, torch.nn.MultiheadAttention)


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups as QCNet's: decay on Linear/GRU/attention weights, none on biases, norms,
    embeddings (Fourier frequencies included) and free parameters such as learnt initial states."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if not p.requires_grad:
                continue
            (decay if isinstance(module, _DECAY_MODULES) and "weight" in name else no_decay).append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def cosine_lambda(total_steps: int, warmup_steps: int):
    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return f


def _versions() -> dict[str, str]:
    return {
        "pctp_sumo": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def _logger(out: Path, enabled: bool) -> logging.Logger:
    log = logging.getLogger(f"pctp_sumo.train.{out.resolve()}")
    log.setLevel(logging.INFO)
    log.propagate = False
    for h in list(log.handlers):
        log.removeHandler(h)
        h.close()
    if enabled:
        h = logging.FileHandler(out / "train.log")
        h.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
        log.addHandler(h)
    else:
        log.addHandler(logging.NullHandler())
    return log


def _tensorboard(out: Path, enabled: bool):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(out / "tensorboard"))


def _open_data(data: Path, run: RunConfig, info: D.DistInfo, progress: bool) -> tuple[SceneCache, SceneCache]:
    """Rank 0 builds the caches, then every rank opens its own lazy view."""
    t = run.train
    kw = dict(workers=t.cache_workers or None)
    if info.is_main:
        for split in ("train", t.val_split):
            open_split(data, split, t.num_history, progress=progress, **kw)
    D.barrier(info)
    return (
        open_split(data, "train", t.num_history, **kw),
        open_split(data, t.val_split, t.num_history, **kw),
    )


def _evaluate(model, val: SceneCache, horizon: int, run: RunConfig, device, out: Path) -> dict[str, float]:
    # Evaluation must not move the training RNG (its DataLoader draws a seed), or a resumed run would
    # continue from another random state than the uninterrupted one.
    with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
        preds = collect_predictions(model, val, horizon, batch_size=run.train.val_batch_size, device=device)
    # A diverged model (e.g. too high a learning rate) predicts NaN while its loss may still be finite.
    check_predictions(preds.loc, preds.prob, source=f"{out}: val predictions (training diverged?)")
    metrics = compute_metrics(preds.loc, preds.prob, preds.target, preds.target_valid, ks=(1, 6))
    return {f"val_{k}": float(v) for k, v in metrics.items()}


def _check_resume(out: Path, data: Path, horizon: int, caches: list[SceneCache]) -> None:
    info = read_run_info(out)
    # The cache folder names carry a key over the scenario files: a changed dataset changes them.
    saved = info.data_caches
    now = {"train": caches[0].folder.name, "val": caches[1].folder.name}
    if saved and saved != now:
        raise PctpError(
            f"{info.path}: the dataset in {data} changed since this run started "
            f"(feature caches {saved} → {now}); start a new --out"
        )
    if info.data != data.resolve():
        raise PctpError(f"{info.path}: run was trained on {info.data}, not {data.resolve()}")
    if info.horizon != horizon:
        raise PctpError(f"{info.path}: run horizon is {info.horizon}, not {horizon}")


def _resume_config(out: Path, config: str | Path | RunConfig | None, horizon: int | None, seed: int | None):
    """The saved RunConfig of the run in ``out``; a given horizon, seed or config must agree with it
    (a config only counts as agreeing when every model and train setting is identical)."""
    saved = read_run_info(out)
    for name, given_value, saved_value in (("horizon", horizon, saved.horizon), ("seed", seed, saved.seed)):
        if given_value is not None and given_value != saved_value:
            raise PctpError(f"{saved.path}: --resume with {name} {given_value}, the run has {saved_value}")
    run = saved.run
    if config is not None:
        diff = config_changes(run, config, seed)
        if diff:
            raise PctpError(
                f"{saved.path}: --resume with a --config that differs from the run's ({diff}); leave out "
                "--config to continue as saved, or use a new --out"
            )
    return dataclasses.replace(run, train=dataclasses.replace(run.train, horizon=saved.horizon))


def train(
    data: str | Path,
    config: str | Path | RunConfig | None = None,
    out: str | Path = "runs/run",
    horizon: int | None = None,
    device: str = "cpu",
    seed: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Train (or, with ``resume``, continue) a run in ``out``; return the run folder."""
    from pctp_sumo.model import build_model

    data, out = Path(data), Path(out)
    if resume and (out / "config.json").is_file():
        run = _resume_config(out, config, horizon, seed)  # a resumed run keeps its own config
    else:
        run = resolve_config("small" if config is None else config, horizon=horizon, seed=seed)
    writable_dir(out, "run folder", create=False)  # before any data is read or written
    info = D.setup(device)
    try:
        return _train(data, run, out, info, resume, progress, build_model)
    finally:
        D.cleanup(info)


@dataclass
class _Progress:
    """Where a run stands: the next epoch, optimizer steps so far, the best val metric, the log rows."""

    epoch: int = 0
    step: int = 0
    best: float = math.inf
    rows: list[dict[str, Any]] = field(default_factory=list)
    grad_norms: list[float] = field(default_factory=list)  # each step's, for train.grad_clip_quantile


@dataclass
class _Fit:
    """The objects one training run steps: ``net`` is ``model`` as called (DDP and/or compiled)."""

    model: torch.nn.Module
    net: Any
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    scaler: torch.amp.GradScaler
    loader: DataLoader
    sampler: DistributedSampler
    steps_per_epoch: int  # optimizer steps in one epoch (train.steps_per_epoch, or a full pass)
    balance: LossBalance | None  # train.loss_balance = "grad_norm": the loss terms' multipliers


def _train(
    data: Path, run: RunConfig, out: Path, info: D.DistInfo, resume: bool, progress: bool, build_model
) -> Path:
    t = run.train
    ckpt_dir = out / "checkpoints"
    _check_start(run, out, info, resume)
    torch.set_num_threads(t.threads or max(1, (os.cpu_count() or 1) // info.world_size))
    kept = t.keep_freed_memory and keep_freed_memory()
    huge = t.huge_pages and use_huge_pages()

    train_set, val_set = _open_data(data, run, info, progress and info.is_main)
    horizon = _horizon(data, t, train_set, val_set)
    if resume:
        _check_resume(out, data, horizon, [train_set, val_set])
    # A model that cannot be built (e.g. pivots that do not divide the horizon) fails before any write.
    torch.manual_seed(t.seed)
    model = build_model(run.model, num_history=t.num_history, horizon=horizon).to(info.device)
    n_params = sum(p.numel() for p in model.parameters())
    if info.is_main:
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            _write_config(out, data, run, horizon, train_set, val_set, info, n_params)
    log = _logger(out, info.is_main)
    log.info(
        f"{'resume' if resume else 'start'}: {run.preset} {run.model.method}, {n_params} parameters, "
        f"horizon {horizon}, {len(train_set)} train / {len(val_set)} val scenes, "
        f"{info.world_size} process(es) on {info.device}, {resolve_precision(t.precision, info.device)}"
        + (" (precision auto)" if t.precision == "auto" else "")
        + ("" if kept or not t.keep_freed_memory else "; train.keep_freed_memory: no glibc mallopt here")
        + ("" if huge or not t.huge_pages else "; train.huge_pages: transparent huge pages are off here")
    )
    if not (bool(getattr(model, "trainable", True)) and n_params > 0):
        return _evaluate_only(model, val_set, horizon, run, out, info, log)

    fit = _setup_fit(model, train_set, horizon, t, info, log)
    state = _restore(ckpt_dir / LAST, fit, info) if resume else _fresh(t, info)
    tb = _tensorboard(out, info.is_main)
    bar = _progress_bar(run, fit.steps_per_epoch, state, progress and info.is_main)
    for epoch in range(state.epoch, t.epochs):
        t0 = time.perf_counter()
        train_means = _train_epoch(fit, epoch, state, t, info, bar, log, ckpt_dir)
        _end_of_epoch(fit, epoch, state, train_means, t0, run, val_set, horizon, out, info, log, tb)
    bar.close()
    if tb is not None:
        tb.close()
    if info.is_main and not (ckpt_dir / BEST).is_file():  # no finite val metric ever: best = last
        save_checkpoint(ckpt_dir / BEST, load_checkpoint(ckpt_dir / LAST))
    log.info("done")
    _close(log)
    return out


def _check_start(run: RunConfig, out: Path, info: D.DistInfo, resume: bool) -> None:
    """Everything that can be refused before any file is read or written."""
    t = run.train
    if t.batch_size % info.world_size:
        raise PctpError(f"train.batch_size = {t.batch_size} is not divisible by {info.world_size} processes")
    check_precision(t.precision, info.device)
    ckpt_dir = out / "checkpoints"
    if resume and not (ckpt_dir / LAST).is_file():
        raise PctpError(f"{ckpt_dir / LAST}: nothing to resume (no last checkpoint in {out})")
    if not resume and (ckpt_dir / LAST).is_file():
        raise PctpError(f"{out}: run folder already has checkpoints; pass --resume or choose a new --out")


def check_precision(precision: str, device: torch.device) -> None:
    """A ``PctpError`` for a precision this device cannot train in."""
    if precision not in PRECISIONS:
        raise PctpError(f"train.precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    if precision == "fp16" and device.type != "cuda":
        raise PctpError("train.precision = 'fp16' needs --device cuda; on CPU use 'bf16' or 'fp32'")
    if precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise PctpError(f"train.precision = 'bf16': {torch.cuda.get_device_name(device)} has no bf16")


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 matrices natively: a CUDA card with bf16, or a CPU with AMX
    tiles (AVX-512 or AVX2 alone convert to float32 inside the kernel)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    amx = getattr(torch.cpu, "_is_amx_tile_supported", None)  # private in torch 2.x: guarded
    return device.type == "cpu" and amx is not None and bool(amx())


def resolve_precision(precision: str, device: torch.device) -> str:
    """The precision a run trains in: ``"auto"`` is bf16 where the device has native bf16 matmuls and
    fp32 elsewhere. No preset uses it by default: on CPU it has not measured faster in training. On
    an AVX2-only AMD EPYC bf16 made the step 1.4× slower; with AMX (Intel Xeon, 2 cores) bf16 matmuls
    run 4–10× faster, but in one-model processes the whole ``paper`` step measured 1.0× fp32 and the
    ``small`` one slower (``benchmarks/bench_train.py --precision bf16 --versus-precision fp32``).
    On a CUDA card it is the precision to try first."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16(device) else "fp32"


def autocast(device: torch.device, precision: str):
    """The forward pass's autocast context (none for fp32): matmuls in the low precision, weights
    and their gradients stay float32 (the master copy AdamW updates)."""
    precision = resolve_precision(precision, device)
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16 if precision == "bf16" else torch.float16)


def to_float32(obj: Any) -> Any:
    """``obj`` (a Prediction, or tensors in dataclasses/lists/tuples) with floating tensors as float32,
    so that the loss is computed in full precision whatever the forward's autocast produced."""
    if isinstance(obj, torch.Tensor):
        return obj.float() if obj.is_floating_point() else obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(
            obj, **{f.name: to_float32(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
        )
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_float32(x) for x in obj)
    return obj


def _horizon(data: Path, t: TrainConfig, train_set: SceneCache, val_set: SceneCache) -> int:
    horizon = t.horizon if t.horizon is not None else train_set.num_future
    for split, ds in (("train", train_set), (t.val_split, val_set)):
        if horizon > ds.num_future:
            raise PctpError(
                f"{data / split}: horizon {horizon} exceeds the {ds.num_future} recorded future steps"
            )
    return horizon


def _write_config(out, data, run, horizon, train_set, val_set, info, n_params) -> None:
    write_json(
        out / "config.json",
        {
            **to_dict(run),
            "data": str(data.resolve()),
            "horizon": horizon,
            "num_history": run.train.num_history,
            "data_caches": {"train": train_set.folder.name, "val": val_set.folder.name},
            "seed": run.train.seed,
            "world_size": info.world_size,
            "device": str(info.device.type),
            "precision_used": resolve_precision(run.train.precision, info.device),
            "num_parameters": n_params,
            "versions": _versions(),
            "command": " ".join(sys.argv),
        },
    )


def _setup_fit(
    model: torch.nn.Module, train_set: SceneCache, horizon: int, t: TrainConfig, info: D.DistInfo, log
) -> _Fit:
    per_rank = t.batch_size // info.world_size
    sampler = DistributedSampler(
        train_set, num_replicas=info.world_size, rank=info.rank, shuffle=True, seed=t.seed, drop_last=False
    )
    loader = DataLoader(
        train_set,
        batch_size=per_rank,
        sampler=sampler,
        collate_fn=functools.partial(Batch.collate, horizon=horizon),
        num_workers=t.num_workers,
        persistent_workers=t.num_workers > 0,
    )
    # fused: one kernel per step for all parameters instead of ~10 ops per parameter tensor
    optimizer = torch.optim.AdamW(param_groups(model, t.weight_decay), lr=t.lr, fused=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, cosine_lambda(t.epochs * epoch_steps(t, len(loader)), t.warmup_steps)
    )
    # fp16 needs loss scaling (its range is narrow); bf16 has float32's range and does not.
    scaler = torch.amp.GradScaler(info.device.type, enabled=t.precision == "fp16")
    # Every method uses all its parameters in each step (checked for all methods and ablations).
    net: Any = DistributedDataParallel(model) if info.enabled else model
    if t.compile:
        net = compiled(net, log.info)
    balance = LossBalance() if t.loss_balance == "grad_norm" else None
    return _Fit(
        model, net, optimizer, scheduler, scaler, loader, sampler, epoch_steps(t, len(loader)), balance
    )


def epoch_steps(t: TrainConfig, batches_per_pass: int) -> int:
    """Optimizer steps per epoch: ``train.steps_per_epoch`` if set, else one pass over the split."""
    return t.steps_per_epoch or batches_per_pass


def _fresh(t: TrainConfig, info: D.DistInfo) -> _Progress:
    torch.manual_seed(t.seed + 1 + info.rank)  # dropout streams differ per rank, fixed per seed
    return _Progress()


def _restore(path: Path, fit: _Fit, info: D.DistInfo) -> _Progress:
    """Model, optimizer, schedule, RNG and log as ``last.pt`` saved them at the end of an epoch.

    The checkpoint is read onto the CPU: ``load_state_dict`` copies weights and optimizer state to
    the parameters' device, and the RNG states must stay CPU byte tensors (``torch.set_rng_state``
    and ``torch.cuda.set_rng_state`` take nothing else)."""
    ckpt = load_checkpoint(path, map_location="cpu")
    fit.model.load_state_dict(ckpt["model"])
    fit.optimizer.load_state_dict(ckpt["optimizer"])
    fit.scheduler.load_state_dict(ckpt["scheduler"])
    if "scaler" in ckpt:
        fit.scaler.load_state_dict(ckpt["scaler"])
    _set_rng_state(info, ckpt["rng"][info.rank] if info.rank < len(ckpt["rng"]) else ckpt["rng"][0])
    if fit.balance is not None and "loss_balance" in ckpt:
        fit.balance.load_state_dict(ckpt["loss_balance"])
    return _Progress(
        ckpt["epoch"], ckpt["step"], ckpt["best"], list(ckpt["log"]), list(ckpt.get("grad_norms", []))
    )


def _epoch_batches(fit: _Fit, epoch: int) -> Iterator[Batch]:
    """The epoch's ``steps_per_epoch`` batches: the start of this epoch's shuffle, continued by
    further shuffles (seeded by epoch and pass) when an epoch is longer than one pass."""

    def passes() -> Iterator[Batch]:
        for k in itertools.count():
            fit.sampler.set_epoch(epoch if k == 0 else epoch * 1_000_003 + k)
            yield from fit.loader

    return itertools.islice(passes(), fit.steps_per_epoch)


def _progress_bar(run: RunConfig, steps_per_epoch: int, state: _Progress, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=run.train.epochs * steps_per_epoch,
        initial=state.epoch * steps_per_epoch,
        desc=f"train {run.model.method}",
        unit="step",
        disable=not enabled,
        dynamic_ncols=True,
    )


def _train_epoch(
    fit: _Fit, epoch: int, state: _Progress, t: TrainConfig, info: D.DistInfo, bar, log, ckpt_dir: Path
) -> dict[str, float]:
    """One pass over this rank's share of the train split; the per-term loss means over all ranks."""
    fit.net.train()
    sums: dict[str, float] = {}
    n_batches = 0
    for i, batch in enumerate(_epoch_batches(fit, epoch)):
        batch = batch.to(info.device)
        if fit.balance is not None and state.step % t.balance_every == 0:
            _measure_balance(fit, batch, t, info)
        with autocast(info.device, t.precision):
            pred = fit.net(batch)
        loss, parts = fit.model.loss(
            batch, to_float32(pred), fit.balance.weights() if fit.balance is not None else None
        )
        if D.any_flag(info, not bool(torch.isfinite(loss))):
            bar.close()
            kept = (
                f"{ckpt_dir / LAST} from the last finished epoch kept"
                if (ckpt_dir / LAST).is_file()
                else "no epoch finished, so no checkpoint was written"
            )
            msg = (
                f"{ckpt_dir.parent}: loss is not finite at epoch {epoch + 1}, step {state.step + 1} "
                f"(batch {i + 1} of {fit.steps_per_epoch}; parts {parts}); stopped, {kept}"
            )
            log.info(msg)
            raise PctpError(msg)
        fit.optimizer.zero_grad(set_to_none=True)
        fit.scaler.scale(loss).backward()
        if t.grad_clip > 0 or t.grad_clip_quantile > 0:
            fit.scaler.unscale_(fit.optimizer)
            norm, limit = clip_gradients(fit.model, t, state.grad_norms)
            # train_clipped in log.csv: the share of steps clipping was active on
            sums["clipped"] = sums.get("clipped", 0.0) + float(norm > limit)
            sums["grad_norm"] = sums.get("grad_norm", 0.0) + norm
        fit.scaler.step(fit.optimizer)
        fit.scaler.update()
        fit.scheduler.step()
        state.step += 1
        n_batches += 1
        loss_value = float(loss.detach())
        for k, v in {"loss": loss_value, **{k: float(v) for k, v in parts.items()}}.items():
            sums[k] = sums.get(k, 0.0) + v
        bar.update()
        bar.set_postfix(epoch=epoch + 1, loss=f"{loss_value:.3f}", lr=f"{fit.scheduler.get_last_lr()[0]:.2e}")
    keys = sorted(sums)
    totals = D.all_reduce_sum(info, torch.tensor([sums[k] for k in keys] + [n_batches], dtype=torch.float64))
    means = {f"train_{k}": float(v / totals[-1]) for k, v in zip(keys, totals[:-1])}
    if fit.balance is not None:  # where the balance stands at the end of the epoch
        means.update({f"balance_{k}": v for k, v in sorted(fit.balance.multipliers.items())})
        means["balance_spread"] = fit.balance.spread()
    return means


def clip_gradients(model: torch.nn.Module, t: TrainConfig, history: list[float]) -> tuple[float, float]:
    """Clip the global gradient norm at ``grad_clip``, or at the ``grad_clip_quantile`` of the finite
    norms in ``history`` (the run's steps so far; this step's is appended); neither set: no clip
    (limit inf). Returns (norm, limit)."""
    params = [p for p in model.parameters() if p.grad is not None]
    total = torch.nn.utils.get_total_norm([p.grad for p in params])
    norm = float(total)
    if t.grad_clip_quantile > 0:
        if math.isfinite(norm):  # an fp16 overflow step (skipped by the scaler) is no scale to keep
            history.append(norm)
        limit = float(np.quantile(history, t.grad_clip_quantile)) if history else math.inf
    else:
        limit = t.grad_clip if t.grad_clip > 0 else math.inf
    if limit < math.inf:
        torch.nn.utils.clip_grads_with_norm_(params, limit, total)
    return norm, limit


def _measure_balance(fit: _Fit, batch: Batch, t: TrainConfig, info: D.DistInfo) -> None:
    """Each loss term's encoder gradient norm on this batch (its own forward, outside DDP and
    compilation, so that no gradient is accumulated or synchronised). With several processes the
    gradients are averaged before the norm is taken, as DDP averages the step's: the norm is then
    the whole batch's, and every process applies the same update."""
    with autocast(info.device, t.precision):
        pred = fit.model(batch)
    grads = encoder_grads(fit.model, fit.model.loss_terms(batch, to_float32(pred)))
    keys = sorted(grads)
    mean = D.all_reduce_sum(info, torch.stack([grads[k] for k in keys])) / info.world_size
    fit.balance.update({k: float(torch.linalg.vector_norm(g)) for k, g in zip(keys, mean)})


def _end_of_epoch(
    fit: _Fit,
    epoch: int,
    state: _Progress,
    train_means: dict[str, float],
    t0: float,
    run: RunConfig,
    val_set: SceneCache,
    horizon: int,
    out: Path,
    info: D.DistInfo,
    log,
    tb,
) -> None:
    """Val metrics (when due), the log row, ``last.pt`` (and ``best.pt`` on a new best), on rank 0."""
    t = run.train
    rng = _gather_rng(info)
    if info.is_main:
        row: dict[str, Any] = {
            "epoch": epoch + 1,
            "step": state.step,
            "lr": float(fit.scheduler.get_last_lr()[0]),
        }
        row.update(train_means)
        if (epoch + 1) % t.val_every == 0 or epoch + 1 == t.epochs:
            row.update(_evaluate(fit.model, val_set, horizon, run, info.device, out))
        row["time_s"] = time.perf_counter() - t0
        if info.device.type == "cuda":  # this process's peak so far (allocator bytes, GiB)
            row["peak_mem_gib"] = torch.cuda.max_memory_allocated(info.device) / 2**30
        state.rows.append(row)
        metric = row.get(f"val_{BEST_METRIC}", math.nan)
        improved = math.isfinite(metric) and metric < state.best
        state.best = metric if improved else state.best
        ckpt = {
            "model": fit.model.state_dict(),
            "optimizer": fit.optimizer.state_dict(),
            "scheduler": fit.scheduler.state_dict(),
            "epoch": epoch + 1,
            "step": state.step,
            "best": state.best,
            "rng": rng,
            "log": state.rows,
            "grad_norms": state.grad_norms,
        }
        if fit.scaler.is_enabled():
            ckpt["scaler"] = fit.scaler.state_dict()
        if fit.balance is not None:
            ckpt["loss_balance"] = fit.balance.state_dict()
        ckpt_dir = out / "checkpoints"
        save_checkpoint(ckpt_dir / LAST, ckpt)
        if improved:
            save_checkpoint(ckpt_dir / BEST, ckpt)
        write_log_csv(out / "log.csv", state.rows)
        log.info(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        if tb is not None:
            for k, v in row.items():
                if isinstance(v, float) and k not in ("time_s",):
                    tb.add_scalar(k.replace("_", "/", 1), v, epoch + 1)
            tb.flush()
    D.barrier(info)


def compile_available(device: torch.device) -> str | None:
    """None when ``torch.compile`` can run on ``device``, else why not (one phrase)."""
    if not hasattr(torch, "compile"):
        return f"torch {torch.__version__} has no torch.compile"
    if device.type == "cpu" and not (shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")):
        return "no C++ compiler on PATH for inductor's CPU kernels"
    if device.type == "cuda":
        try:
            import triton  # noqa: F401
        except ImportError:
            return "triton is not installed"
    return None


class compiled:  # noqa: N801 - used like a function: compiled(module, log)
    """``torch.compile(module, dynamic=True)`` called in place of ``module``; if compilation is not
    available or fails at a call, a log line says why and the eager module runs from then on
    (dynamic shapes: every batch has other agent/polygon counts)."""

    def __init__(self, module: torch.nn.Module, log=print) -> None:
        self.module, self.log = module, log
        device = next(module.parameters()).device
        why = compile_available(device)
        self.fn = None if why else torch.compile(module, dynamic=True)
        if why:
            log(f"train.compile: {why}; running eager")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["module"], name)

    def __call__(self, *args, **kwargs):
        if self.fn is not None:
            import torch._dynamo

            try:
                return self.fn(*args, **kwargs)
            except torch._dynamo.exc.BackendCompilerFailed as e:
                self.log(f"train.compile: {type(e).__name__}: {str(e).splitlines()[0]}; running eager")
                self.fn = None
        return self.module(*args, **kwargs)


def _close(log: logging.Logger) -> None:
    for h in list(log.handlers):  # many runs in one process (sweeps): do not keep files open
        log.removeHandler(h)
        h.close()


def _rng_state(info: D.DistInfo) -> torch.Tensor:
    """This process's torch RNG state (CPU, plus its CUDA device's appended when on GPU)."""
    state = torch.get_rng_state()
    if info.device.type == "cuda":
        state = torch.cat([state, torch.cuda.get_rng_state(info.device)])
    return state


def _set_rng_state(info: D.DistInfo, state: torch.Tensor) -> None:
    """Restore ``_rng_state``'s tensor (a CPU ``uint8`` tensor, as saved)."""
    if state.device.type != "cpu" or state.dtype != torch.uint8:
        raise PctpError(f"RNG state must be a CPU uint8 tensor, got {state.dtype} on {state.device}")
    n = torch.get_rng_state().numel()
    torch.set_rng_state(state[:n])
    if info.device.type == "cuda" and state.numel() > n:
        torch.cuda.set_rng_state(state[n:], info.device)


def _gather_rng(info: D.DistInfo) -> list[torch.Tensor]:
    if not info.enabled:
        return [_rng_state(info)]
    import torch.distributed as dist

    states: list[Any] = [None] * info.world_size
    dist.all_gather_object(states, _rng_state(info))
    return states


def _evaluate_only(model, val_set, horizon, run, out, info, log) -> Path:
    if info.is_main:
        row: dict[str, Any] = {"epoch": 0, "step": 0, "lr": 0.0}
        t0 = time.perf_counter()
        row.update(_evaluate(model, val_set, horizon, run, info.device, out))
        row["time_s"] = time.perf_counter() - t0
        state = {
            "model": model.state_dict(),
            "epoch": 0,
            "step": 0,
            "best": row.get(f"val_{BEST_METRIC}", math.nan),
            "rng": [torch.get_rng_state()],
            "log": [row],
        }
        for name in (LAST, BEST):
            save_checkpoint(out / "checkpoints" / name, state)
        write_log_csv(out / "log.csv", [row])
        log.info(
            f"{run.model.method} has no weights: evaluated only; "
            + " ".join(f"{k}={v:.4g}" for k, v in row.items() if isinstance(v, float))
        )
    D.barrier(info)
    _close(log)
    return out
