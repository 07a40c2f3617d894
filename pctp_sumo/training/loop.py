"""``train``: one readable training loop (nanoGPT-style) for every method.

Per epoch: a seeded shuffle of the train split (the same order for any process count), AdamW steps on
``model.loss`` under the run's schedule (cosine, or WSD with cool-down branches: ``wsd.py``), val AV2
metrics on the focal agents (rank 0), a ``log.csv`` row and atomic ``best.pt`` / ``last.pt`` (lowest
val ``brier_minFDE_6``), with ``last.pt`` also every ``checkpoint_every`` steps. ``resume=True`` goes on
from ``last.pt`` as an uninterrupted run would. A non-finite loss stops with a ``PctpError`` naming
the step. Methods with no weights (``cv``) are evaluated once and checkpointed, not fitted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.constants import CHECKPOINT_DIR, RUN_CONFIG_FILE
from pctp_sumo.data.cache import SceneCache
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import writable_dir
from pctp_sumo.overrides import Override
from pctp_sumo.training import distributed as D
from pctp_sumo.training.balance import measure_balance
from pctp_sumo.training.checkpoint import BEST, LAST, commit_epoch, load_checkpoint, run_lock, save_checkpoint
from pctp_sumo.training.config import RunConfig, num_epochs, resolve_config, total_steps
from pctp_sumo.training.device import AUTO, resolve_device
from pctp_sumo.training.fit import Fit, epoch_batches, setup_fit
from pctp_sumo.training.memory import keep_freed_memory, use_huge_pages
from pctp_sumo.training.optim import clip_gradients_on_device
from pctp_sumo.training.precision import autocast, resolve_precision, to_float32
from pctp_sumo.training.progress import (
    Progress,
    add_clip_sums,
    checkpoint_state,
    fresh_progress,
    restore_progress,
    save_mid_epoch,
)
from pctp_sumo.training.rng import gather_rng, set_rng_state
from pctp_sumo.training.runinfo import read_run_info
from pctp_sumo.training.runlog import (
    close_logger,
    progress_bar,
    run_logger,
    stopped_message,
    tensorboard_writer,
    warn_warmup,
)
from pctp_sumo.training.schedule import CONSTANT_CHECKPOINT
from pctp_sumo.training.start import (
    check_resume,
    check_start,
    open_data,
    record_resume,
    resolve_horizon,
    resume_config,
    write_run_config,
)
from pctp_sumo.training.tf32 import set_tf32
from pctp_sumo.training.validation import BEST_METRIC, evaluate_only, val_metrics
from pctp_sumo.training.wsd import train_wsd


def train(
    data: str | Path,
    config: str | Path | RunConfig | None = None,
    out: str | Path = "runs/run",
    horizon: int | None = None,
    device: str = AUTO,
    seed: int | None = None,
    resume: bool = False,
    progress: bool = True,
    overrides: Sequence[Override] = (),
    after_branch: Callable[[int, Path], None] | None = None,
    until_branch: int | None = None,
) -> Path:
    """Train (or, with ``resume``, continue or extend) a run in ``out`` on ``device`` (cpu, cuda[:N],
    or auto: cuda where available); return the run folder. ``overrides`` are ``--set`` settings
    applied on top of ``config``. With ``schedule = "wsd"`` the constant phase and its cool-down
    branches are trained in step order (the trunk to the first branch point, that branch, the trunk
    on to the next, ...); ``after_branch(step, branch folder)`` is called when a branch has finished,
    and ``until_branch`` stops after the branch at that step (the rest follows on a later resume)."""
    from pctp_sumo.model import build_model

    data, out = Path(data), Path(out)
    if resume and (out / RUN_CONFIG_FILE).is_file():
        run = resume_config(out, config, horizon, seed, overrides)  # a resumed run keeps its own config
    else:
        run = resolve_config(
            "small" if config is None else config, horizon=horizon, seed=seed, overrides=overrides
        )
    writable_dir(out, "run folder", create=False)  # before any data is read or written
    info = D.setup(resolve_device(device)[0])
    try:
        with run_lock(out) if info.is_main else contextlib.nullcontext():
            if run.train.schedule == "wsd" and not run.train.branch_step:
                return train_wsd(
                    _train, data, run, out, info, resume, progress, build_model, after_branch, until_branch
                )
            return _train(data, run, out, info, resume, progress, build_model)
    finally:
        D.cleanup(info)


@dataclass(frozen=True)
class _Context:
    """What stays fixed while a run trains: its config, folder, processes, logs and val split."""

    run: RunConfig
    out: Path
    info: D.DistInfo
    log: logging.Logger
    tb: Any  # a TensorBoard SummaryWriter, or None
    val_set: SceneCache
    horizon: int

    @property
    def ckpt_dir(self) -> Path:
        return self.out / CHECKPOINT_DIR


def _train(
    data: Path,
    run: RunConfig,
    out: Path,
    info: D.DistInfo,
    resume: bool,
    progress: bool,
    build_model,
    until_epoch: int | None = None,
    start_from: Path | None = None,
) -> Path:
    """Train ``out`` up to epoch ``until_epoch`` (default: the run's end). ``start_from``: a new run
    (a cool-down branch) starts from that checkpoint's model, optimizer, schedule, RNG and log (its
    best val metric counts from here on) instead of from scratch."""
    t = run.train
    ckpt_dir = out / CHECKPOINT_DIR
    check_start(run, out, info, resume)
    torch.set_num_threads(t.threads or max(1, (os.cpu_count() or 1) // info.world_size))
    if info.device.type == "cuda":
        set_tf32(t.tf32)
    kept = t.keep_freed_memory and keep_freed_memory()
    huge = t.huge_pages and use_huge_pages()

    train_set, val_set = open_data(data, run, info, progress and info.is_main)
    horizon = resolve_horizon(data, t, train_set, val_set)
    # Resolved once: from here on the run's config carries its horizon, and config.json records it.
    run = dataclasses.replace(run, train=dataclasses.replace(t, horizon=horizon))
    t = run.train
    if resume:
        check_resume(out, data, horizon, [train_set, val_set])
    # --resume of a run stopped before its first checkpoint: it starts again from step 0
    restart = resume and not (ckpt_dir / LAST).is_file()
    # A model that cannot be built (e.g. pivots that do not divide the horizon) fails before any write.
    torch.manual_seed(t.seed)
    model = build_model(run.model, num_history=t.num_history, horizon=horizon).to(info.device)
    n_params = sum(p.numel() for p in model.parameters())
    resumed = resume and (out / RUN_CONFIG_FILE).is_file()
    run_id = read_run_info(out).run_id if resumed else uuid.uuid4().hex

    def start_folder() -> None:
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_run_config(out, data, run, horizon, train_set, val_set, info, n_params, run_id)
        else:
            record_resume(out, run)

    D.on_main(info, start_folder, "writing the run folder")
    log = run_logger(out, info.is_main)
    if restart:
        log.info("resume: no checkpoint was written before the run stopped; starting again from step 0")
    log.info(
        f"{'resume' if resume else 'start'}: {run.preset} {run.model.method}, {n_params} parameters, "
        f"horizon {horizon}, {len(train_set)} train / {len(val_set)} val scenes, "
        f"{info.world_size} process(es) on {info.device}, {resolve_precision(t.precision, info.device)}"
        + (" (precision auto)" if t.precision == "auto" else "")
        + (f", tf32 {'on' if t.tf32 else 'off'}" if info.device.type == "cuda" else "")
        + ("" if kept or not t.keep_freed_memory else "; train.keep_freed_memory: no glibc mallopt here")
        + ("" if huge or not t.huge_pages else "; train.huge_pages: transparent huge pages are off here")
    )
    if not (bool(getattr(model, "trainable", True)) and n_params > 0):
        return evaluate_only(model, val_set, horizon, run, out, info, log, run_id)

    fit = setup_fit(model, train_set, horizon, t, info, log)
    if resume and not restart:
        state = restore_progress(ckpt_dir / LAST, fit, info)
        log.info(f"resume: from step {state.step} (epoch {state.epoch + 1}, batch {state.batch})")
    elif start_from is not None:
        state = restore_progress(start_from, fit, info, new_run_id=run_id)
        state.best = math.inf
    else:
        state = fresh_progress(t, info, run_id)
    total, epochs = total_steps(t, fit.steps_per_epoch), num_epochs(t, fit.steps_per_epoch)
    warn_warmup(t, total, log, info)
    ctx = _Context(run, out, info, log, tensorboard_writer(out, info.is_main), val_set, horizon)
    bar = progress_bar(run, total, state.step, progress and info.is_main)
    try:
        for epoch in range(state.epoch, epochs if until_epoch is None else min(until_epoch, epochs)):
            t0 = time.perf_counter() - state.seconds
            stop = min(fit.steps_per_epoch, total - epoch * fit.steps_per_epoch)
            train_means = _train_epoch(ctx, fit, state, epoch, stop, bar)
            _end_of_epoch(ctx, fit, state, epoch, train_means, t0, last=epoch + 1 == epochs)
    except KeyboardInterrupt:
        if info.is_main:
            print(stopped_message(out, state, t), file=sys.stderr, flush=True)
        raise
    bar.close()
    if ctx.tb is not None:
        ctx.tb.close()
    finished = until_epoch is None or max(state.epoch, until_epoch) >= epochs
    if finished and info.is_main and not (ckpt_dir / BEST).is_file():  # no finite val metric: best = last
        save_checkpoint(ckpt_dir / BEST, load_checkpoint(ckpt_dir / LAST))
    log.info("done" if finished else f"paused at epoch {until_epoch} of {epochs}")
    close_logger(log)
    return out


def _train_epoch(ctx: _Context, fit: Fit, state: Progress, epoch: int, stop: int, bar) -> dict[str, float]:
    """The epoch's ``stop`` batches of this rank's share of the train split (from ``state.batch`` on
    after a mid-epoch resume), with ``last.pt`` every ``train.checkpoint_every`` steps; the per-term
    loss means over all ranks."""
    t, info, ckpt_dir = ctx.run.train, ctx.info, ctx.ckpt_dir
    fit.net.train()
    sums, n_batches = state.sums, state.batches
    # steps clipped and their norms, summed on the device and read at checkpoints and the epoch's end
    clip_sums = torch.zeros(2, dtype=torch.float64, device=info.device)
    batches = iter(epoch_batches(fit, epoch, stop))
    for _ in range(state.batch):  # a mid-epoch resume: the batches done before the checkpoint
        next(batches)
    if state.rng is not None:  # ... then the random state as it was after them
        set_rng_state(info, state.rng)
        state.rng = None
    t_epoch = time.perf_counter() - state.seconds
    for i, batch in enumerate(batches, state.batch):
        batch = batch.to(info.device)
        if fit.balance is not None and state.step % t.balance_every == 0:
            measure_balance(fit.model, fit.balance, batch, t.precision, info, fit.scaler)
        with autocast(info.device, t.precision):
            pred = fit.net(batch)
        loss, parts = fit.model.loss(
            batch, to_float32(pred), fit.balance.weights() if fit.balance is not None else None
        )
        # the step's one read-back of the loss: for the log, the progress bar and the NaN stop
        logged = dict(zip(["loss", *parts], torch.stack([loss.detach(), *parts.values()]).tolist()))
        parts = {k: v for k, v in logged.items() if k != "loss"}
        if D.any_flag(info, not math.isfinite(logged["loss"])):
            bar.close()
            kept = (
                f"{ckpt_dir / LAST} from step {state.saved_step} kept"
                if state.saved_step is not None and (ckpt_dir / LAST).is_file()
                else "no checkpoint was written yet"
            )
            msg = (
                f"{ckpt_dir.parent}: loss is not finite at epoch {epoch + 1}, step {state.step + 1} "
                f"(batch {i + 1} of {fit.steps_per_epoch}; parts {parts}); stopped, {kept}"
            )
            ctx.log.info(msg)
            raise PctpError(msg)
        fit.optimizer.zero_grad(set_to_none=True)
        fit.scaler.scale(loss).backward()
        if t.grad_clip > 0 or t.grad_clip_quantile > 0:
            fit.scaler.unscale_(fit.optimizer)
            norm, limit = clip_gradients_on_device(fit.model, t, state.grad_norms)
            # train_clipped in log.csv: the share of steps clipping was active on (summed on the
            # device, read at checkpoints and at the end of the epoch)
            clip_sums = clip_sums + torch.stack([(norm > limit).double(), norm.double()])
        fit.scaler.step(fit.optimizer)
        fit.scaler.update()
        fit.scheduler.step()
        if fit.ema is not None:
            fit.ema.update(fit.model)
        state.step += 1
        n_batches += 1
        for k, v in logged.items():
            sums[k] = sums.get(k, 0.0) + v
        bar.update()
        bar.set_postfix(
            epoch=epoch + 1, loss=f"{logged['loss']:.3f}", lr=f"{fit.scheduler.get_last_lr()[0]:.2e}"
        )
        if t.checkpoint_every and state.step % t.checkpoint_every == 0 and i + 1 < stop:
            add_clip_sums(sums, clip_sums, t)
            within = (i + 1, sums, n_batches, time.perf_counter() - t_epoch)
            save_mid_epoch(ctx.out, info, fit, state, epoch, *within)
    add_clip_sums(sums, clip_sums, t)
    state.batch, state.sums, state.batches, state.seconds = 0, {}, 0, 0.0
    keys = sorted(sums)
    totals = D.all_reduce_sum(info, torch.tensor([sums[k] for k in keys] + [n_batches], dtype=torch.float64))
    means = {f"train_{k}": float(v / totals[-1]) for k, v in zip(keys, totals[:-1])}
    if fit.balance is not None:  # where the balance stands at the end of the epoch
        means.update({f"balance_{k}": v for k, v in sorted(fit.balance.multipliers.items())})
        means["balance_spread"] = fit.balance.spread()
    return means


def _end_of_epoch(
    ctx: _Context,
    fit: Fit,
    state: Progress,
    epoch: int,
    train_means: dict[str, float],
    t0: float,
    last: bool,
) -> None:
    """Val metrics (when due, and after the ``last`` epoch), the log row, ``last.pt`` (and
    ``best.pt`` on a new best), on rank 0. ``t0`` is the epoch's start (``time.perf_counter``)."""
    run, info, t = ctx.run, ctx.info, ctx.run.train
    rng = gather_rng(info)

    def validate_and_save() -> None:
        row: dict[str, Any] = {
            "epoch": epoch + 1,
            "step": state.step,
            "lr": float(fit.scheduler.get_last_lr()[0]),
        }
        row.update(train_means)
        if (epoch + 1) % t.val_every == 0 or last:
            with fit.ema.swapped_in(fit.model) if fit.ema is not None else contextlib.nullcontext():
                row.update(val_metrics(fit.model, ctx.val_set, ctx.horizon, run, info.device, ctx.out))
        row["time_s"] = time.perf_counter() - t0
        if info.device.type == "cuda":  # this process's peak so far (allocator bytes, GiB)
            row["peak_mem_gib"] = torch.cuda.max_memory_allocated(info.device) / 2**30
        state.rows.append(row)
        metric = row.get(f"val_{BEST_METRIC}", math.nan)
        improved = math.isfinite(metric) and metric < state.best
        state.best = metric if improved else state.best
        ckpt = checkpoint_state(fit, state, epoch, rng)
        if t.schedule == "wsd" and not t.branch_step and state.step in t.cooldowns:  # a branch point
            save_checkpoint(ctx.ckpt_dir / CONSTANT_CHECKPOINT.format(step=state.step), ckpt)
        commit_epoch(ctx.out, ckpt, improved, state.rows)
        ctx.log.info(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
        if ctx.tb is not None:
            for k, v in row.items():
                if isinstance(v, float) and k not in ("time_s",):
                    ctx.tb.add_scalar(k.replace("_", "/", 1), v, epoch + 1)
            ctx.tb.flush()

    D.on_main(info, validate_and_save, f"validating and checkpointing epoch {epoch + 1}")
    state.saved_step = state.step
