"""Where a run stands (``Progress``) and what ``last.pt`` holds to resume it where it stood."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import load_checkpoint
from pctp_sumo.training.config import TrainConfig
from pctp_sumo.training.fit import Fit
from pctp_sumo.training.rng import set_rng_state


@dataclass
class Progress:
    """Where a run stands: the next epoch, optimizer steps so far, the best val metric, the log rows."""

    epoch: int = 0
    step: int = 0
    best: float = math.inf
    rows: list[dict[str, Any]] = field(default_factory=list)
    grad_norms: list[float] = field(default_factory=list)  # each step's, for train.grad_clip_quantile


def fresh_progress(t: TrainConfig, info: D.DistInfo) -> Progress:
    torch.manual_seed(t.seed + 1 + info.rank)  # dropout streams differ per rank, fixed per seed
    return Progress()


def restore_progress(path: Path, fit: Fit, info: D.DistInfo) -> Progress:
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
    set_rng_state(info, ckpt["rng"][info.rank] if info.rank < len(ckpt["rng"]) else ckpt["rng"][0])
    if fit.balance is not None and "loss_balance" in ckpt:
        fit.balance.load_state_dict(ckpt["loss_balance"])
    return Progress(
        ckpt["epoch"], ckpt["step"], ckpt["best"], list(ckpt["log"]), list(ckpt.get("grad_norms", []))
    )


def checkpoint_state(fit: Fit, state: Progress, epoch: int, rng: list[torch.Tensor]) -> dict[str, Any]:
    """What ``last.pt`` holds after ``epoch``: everything a resumed run restores (``restore_progress``)."""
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
    return ckpt
