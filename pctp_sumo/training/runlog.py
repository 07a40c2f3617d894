"""What a run reports while it trains: ``train.log``, TensorBoard events, the progress bar."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from pctp_sumo.constants import TENSORBOARD_DIR, TRAIN_LOG_FILE
from pctp_sumo.training import distributed as D
from pctp_sumo.training.config import RunConfig, TrainConfig
from pctp_sumo.training.progress import Progress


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


def warn_warmup(t: TrainConfig, total: int, log: logging.Logger, info: D.DistInfo) -> None:
    """A warning when the linear warm-up does not end before the run does."""
    if t.warmup_steps >= total > 0:
        msg = (
            f"warning: train.warmup_steps = {t.warmup_steps} is not shorter than the run ({total} steps): "
            "the rate rises for the whole run and never decays; lower train.warmup_steps"
        )
        log.info(msg)
        if info.is_main:
            print(f"pctp-sumo train: {msg}", file=sys.stderr, flush=True)


def stopped_message(out: Path, state: Progress, t: TrainConfig) -> str:
    """Where an interrupted run stopped and where ``--resume`` goes on from."""
    if state.saved_step is None:
        every = f"every {t.checkpoint_every} steps and " if t.checkpoint_every else ""
        return (
            f"pctp-sumo train: {out}: stopped at step {state.step}, before the first checkpoint "
            f"({every}at each epoch's end); --resume starts the run again from step 0"
        )
    return (
        f"pctp-sumo train: {out}: stopped at step {state.step}; --resume continues from the checkpoint "
        f"at step {state.saved_step}"
    )
