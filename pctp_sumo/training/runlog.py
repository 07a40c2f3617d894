"""What a run reports while it trains: ``train.log``, TensorBoard events, the progress bar."""

from __future__ import annotations

import logging
from pathlib import Path

from pctp_sumo.constants import TENSORBOARD_DIR, TRAIN_LOG_FILE
from pctp_sumo.training.config import RunConfig


def run_logger(out: Path, enabled: bool) -> logging.Logger:
    log = logging.getLogger(f"pctp_sumo.train.{out.resolve()}")
    log.setLevel(logging.INFO)
    log.propagate = False
    for h in list(log.handlers):
        log.removeHandler(h)
        h.close()
    if enabled:
        h = logging.FileHandler(out / TRAIN_LOG_FILE)
        h.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
        log.addHandler(h)
    else:
        log.addHandler(logging.NullHandler())
    return log


def tensorboard_writer(out: Path, enabled: bool):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(out / TENSORBOARD_DIR))


def progress_bar(run: RunConfig, total_steps: int, start_step: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total_steps,
        initial=start_step,
        desc=f"train {run.model.method}",
        unit="step",
        disable=not enabled,
        dynamic_ncols=True,
    )


def close_logger(log: logging.Logger) -> None:
    for h in list(log.handlers):  # many runs in one process (sweeps): do not keep files open
        log.removeHandler(h)
        h.close()
