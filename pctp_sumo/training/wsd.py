"""WSD training in step order: the trunk up to each cool-down branch point, then that branch."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from pctp_sumo.constants import CHECKPOINT_DIR, LAST_CHECKPOINT
from pctp_sumo.training import distributed as D
from pctp_sumo.training.config import RunConfig
from pctp_sumo.training.schedule import CONSTANT_CHECKPOINT, branch_dir


def train_wsd(
    segment: Callable[..., Path],
    data,
    run: RunConfig,
    out: Path,
    info: D.DistInfo,
    resume,
    progress,
    build_model,
    after_branch,
    until_branch,
) -> Path:
    """The trunk up to each branch point in turn, then that branch from the trunk's checkpoint there;
    ``segment`` trains one stretch (the loop's ``_train``).
    Each segment restores the trunk from ``last.pt`` as a resumed run does, so the constant phase
    is the same bits whichever branches are listed or already done."""
    t = run.train
    for s in t.cooldowns:
        if until_branch is not None and s > until_branch:
            break
        segment(data, run, out, info, resume, progress, build_model, until_epoch=s // t.steps_per_epoch)
        resume = True
        branch = branch_dir(out, s)
        if info.is_main:
            branch.mkdir(exist_ok=True)
        D.barrier(info)
        brun = dataclasses.replace(run, train=dataclasses.replace(t, branch_step=s))
        start = out / CHECKPOINT_DIR / CONSTANT_CHECKPOINT.format(step=s)
        branch_resume = (branch / CHECKPOINT_DIR / LAST_CHECKPOINT).is_file()
        segment(data, brun, branch, info, branch_resume, progress, build_model, start_from=start)
        if after_branch is not None and info.is_main:
            after_branch(s, branch)
        D.barrier(info)
    return out
