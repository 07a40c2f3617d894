"""Where a run stands (``Progress``) and what ``last.pt`` holds to resume it where it stood."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import check_run_id, commit_epoch, load_checkpoint, settle_resume
from pctp_sumo.training.config import TrainConfig
from pctp_sumo.training.fit import Fit
from pctp_sumo.training.rng import gather_rng, set_rng_state
from pctp_sumo.training.runinfo import read_run_info


@dataclass
class Progress:
    """Where a run stands: the epoch in progress (or next), optimizer steps so far, the best val
    metric, the log rows; within an epoch: batches done, their loss sums (over all processes) and
    seconds, and the RNG state to continue from once a mid-epoch resume has skipped those batches."""

    epoch: int = 0
    step: int = 0
    best: float = math.inf
    rows: list[dict[str, Any]] = field(default_factory=list)
    grad_norms: list[float] = field(default_factory=list)  # each step's, for train.grad_clip_quantile
    batch: int = 0
    sums: dict[str, float] = field(default_factory=dict)
    batches: int = 0
    seconds: float = 0.0
    rng: Any = None  # set by a mid-epoch restore, consumed by the epoch that continues
    saved_step: int | None = None  # the step of the newest last.pt (None: none yet)
    run_id: str = ""  # config.json's; every checkpoint carries it, so a foreign last.pt is refused


@dataclass(frozen=True)
class WithinEpoch:
    """A mid-epoch checkpoint's position: batches done, their loss sums over all processes, seconds."""

    batch: int
    sums: dict[str, float]
    batches: int
    seconds: float


def fresh_progress(t: TrainConfig, info: D.DistInfo, run_id: str) -> Progress:
    torch.manual_seed(t.seed + 1 + info.rank)  # dropout streams differ per rank, fixed per seed
    return Progress(run_id=run_id)


def restore_progress(path: Path, fit: Fit, info: D.DistInfo, new_run_id: str | None = None) -> Progress:
    """Model, optimizer, schedule, RNG and log as ``last.pt`` saved them, at an epoch's end or within
    an epoch (then the RNG state is set by the epoch once it has skipped the batches done).

    The checkpoint is read onto the CPU: ``load_state_dict`` copies weights and optimizer state to
    the parameters' device, and the RNG states must stay CPU byte tensors (``torch.set_rng_state``
    and ``torch.cuda.set_rng_state`` take nothing else). ``new_run_id``: the checkpoint is the start
    point of another run (a cool-down branch starts from its trunk's): it is checked against its own
    run and that run's folder is left as it is; the progress carries the new run's id."""
    ckpt = load_checkpoint(path, map_location="cpu")
    run_dir = path.parent.parent
    run_id = read_run_info(run_dir).run_id
    check_run_id(path, ckpt, run_id)
    if info.is_main and new_run_id is None:
        settle_resume(run_dir, ckpt)
    fit.model.load_state_dict(ckpt["model"])
    fit.optimizer.load_state_dict(ckpt["optimizer"])
    fit.scheduler.load_state_dict(ckpt["scheduler"])
    # The next step's rate from this run's schedule: the saved one if unchanged, the longer
    # schedule's at this step when the run is extended (a cosine's tail restarts from there).
    for group, base, fn in zip(fit.optimizer.param_groups, fit.scheduler.base_lrs, fit.scheduler.lr_lambdas):
        group["lr"] = base * fn(fit.scheduler.last_epoch)
    if "scaler" in ckpt:
        fit.scaler.load_state_dict(ckpt["scaler"])
    rng = ckpt["rng"][info.rank] if info.rank < len(ckpt["rng"]) else ckpt["rng"][0]
    batch = int(ckpt.get("batch", 0))
    if batch == 0:
        set_rng_state(info, rng)
    if fit.balance is not None and "loss_balance" in ckpt:
        fit.balance.load_state_dict(ckpt["loss_balance"])
    if fit.ema is not None and "ema" in ckpt:
        fit.ema.load_state_dict(ckpt["ema"])
    state = Progress(
        ckpt["epoch"], ckpt["step"], ckpt["best"], list(ckpt["log"]), list(ckpt.get("grad_norms", []))
    )
    if batch:
        state.batch, state.rng, state.seconds = batch, rng, float(ckpt.get("epoch_seconds", 0.0))
        if info.is_main:  # the other processes' shares are in rank 0's sums already
            state.sums, state.batches = dict(ckpt["epoch_sums"]), int(ckpt["epoch_batches"])
    state.saved_step, state.run_id = state.step, new_run_id or run_id
    return state


def checkpoint_state(
    fit: Fit, state: Progress, epoch: int, rng: list[torch.Tensor], within: WithinEpoch | None = None
) -> dict[str, Any]:
    """What ``last.pt`` holds after ``epoch`` (or, ``within`` it, after some of its batches):
    everything a resumed run restores (``restore_progress``)."""
    ckpt = {
        "model": fit.model.state_dict(),
        "optimizer": fit.optimizer.state_dict(),
        "scheduler": fit.scheduler.state_dict(),
        "epoch": epoch + 1 if within is None else epoch,
        "batch": 0 if within is None else within.batch,
        "step": state.step,
        "best": state.best,
        "rng": rng,
        "log": state.rows,
        "grad_norms": state.grad_norms,
        "run_id": state.run_id,
    }
    if fit.scaler.is_enabled():
        ckpt["scaler"] = fit.scaler.state_dict()
    if fit.balance is not None:
        ckpt["loss_balance"] = fit.balance.state_dict()
    if fit.ema is not None:
        ckpt["ema"] = fit.ema.state_dict()
    if within is not None:
        ckpt.update(epoch_sums=within.sums, epoch_batches=within.batches, epoch_seconds=within.seconds)
    return ckpt


def add_clip_sums(sums: dict[str, float], clip_sums: torch.Tensor, t: TrainConfig) -> None:
    """Move the device's (steps clipped, norm sum) into ``sums`` (one read-back) and zero them."""
    if t.grad_clip > 0 or t.grad_clip_quantile > 0:
        clipped, norms = clip_sums.tolist()
        sums["clipped"] = sums.get("clipped", 0.0) + clipped
        sums["grad_norm"] = sums.get("grad_norm", 0.0) + norms
        clip_sums.zero_()


def save_mid_epoch(
    out: Path,
    info: D.DistInfo,
    fit: Fit,
    state: Progress,
    epoch: int,
    batch: int,
    sums: dict[str, float],
    n_batches: int,
    seconds: float,
) -> None:
    """``last.pt`` after ``batch`` batches of ``epoch``: what an epoch's end saves, plus the batches
    done and their loss sums over all processes, so that a resume continues the same epoch."""
    keys = sorted(sums)
    totals = D.all_reduce_sum(info, torch.tensor([sums[k] for k in keys] + [n_batches], dtype=torch.float64))
    rng = gather_rng(info)

    def save() -> None:
        done = {k: float(v) for k, v in zip(keys, totals[:-1])}
        within = WithinEpoch(batch, done, int(totals[-1]), seconds)
        commit_epoch(out, checkpoint_state(fit, state, epoch, rng, within), False, None)

    D.on_main(info, save, f"writing the checkpoint at step {state.step}")
    state.saved_step = state.step
