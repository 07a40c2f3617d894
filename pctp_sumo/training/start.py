"""What a run checks and writes before its first step: refusals, the resumed config, the horizon,
and ``config.json`` (read back by ``pctp_sumo.training.runinfo``)."""

from __future__ import annotations

import dataclasses
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from pctp_sumo import __version__
from pctp_sumo.config import to_dict
from pctp_sumo.constants import CHECKPOINT_DIR, RUN_CONFIG_FILE
from pctp_sumo.data.cache import SceneCache, open_split
from pctp_sumo.errors import PctpError
from pctp_sumo.overrides import Override
from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import LAST
from pctp_sumo.training.config import RunConfig, TrainConfig, resumed_config
from pctp_sumo.training.precision import check_precision, resolve_precision
from pctp_sumo.training.runinfo import RunRecord, read_run_info, write_run_info


def versions() -> dict[str, str]:
    return {
        "pctp_sumo": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def check_start(run: RunConfig, out: Path, info: D.DistInfo, resume: bool) -> None:
    """Everything that can be refused before any file is read or written."""
    t = run.train
    if t.batch_size % info.world_size:
        raise PctpError(f"train.batch_size = {t.batch_size} is not divisible by {info.world_size} processes")
    check_precision(t.precision, info.device)
    ckpt_dir = out / CHECKPOINT_DIR
    # a run stopped before its first checkpoint has its config.json: --resume starts it again
    if resume and not (ckpt_dir / LAST).is_file() and not (out / RUN_CONFIG_FILE).is_file():
        raise PctpError(f"{ckpt_dir / LAST}: nothing to resume (no run in {out})")
    if not resume and (ckpt_dir / LAST).is_file():
        raise PctpError(f"{out}: run folder already has checkpoints; pass --resume or choose a new --out")


def check_resume(out: Path, data: Path, horizon: int, caches: list[SceneCache]) -> None:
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


def resume_config(
    out: Path,
    config: str | Path | RunConfig | None,
    horizon: int | None,
    seed: int | None,
    overrides: Sequence[Override] = (),
) -> RunConfig:
    """The saved RunConfig of the run in ``out``; a given horizon, seed, config or override must
    agree with it, except for the settings a resumed run may change (``RESUME_FREE``: more epochs or
    steps extend a finished run)."""
    saved = read_run_info(out)
    for name, given_value, saved_value in (("horizon", horizon, saved.horizon), ("seed", seed, saved.seed)):
        if given_value is not None and given_value != saved_value:
            raise PctpError(f"{saved.path}: --resume with {name} {given_value}, the run has {saved_value}")
    run = resumed_config(saved.run, config, seed, overrides, str(saved.path))
    return dataclasses.replace(run, train=dataclasses.replace(run.train, horizon=saved.horizon))


def record_resume(out: Path, run: RunConfig) -> None:
    """Make ``config.json``'s train settings the ones the run now continues under (an extension
    changes epochs or steps), each change listed under ``resumed`` as [before, after]."""
    saved = read_run_info(out)
    before, now = to_dict(saved.run.train), to_dict(run.train)
    changed = [k for k, v in now.items() if k != "horizon" and before.get(k) != v]
    if changed:
        train = dataclasses.replace(saved.run.train, **{k: getattr(run.train, k) for k in changed})
        resumed = (*saved.record.resumed, {k: [before.get(k), now[k]] for k in changed})
        record = dataclasses.replace(saved.record, resumed=resumed)
        write_run_info(out, dataclasses.replace(saved.run, train=train), record)


def resolve_horizon(data: Path, t: TrainConfig, train_set: SceneCache, val_set: SceneCache) -> int:
    horizon = t.horizon if t.horizon is not None else train_set.num_future
    for split, ds in (("train", train_set), (t.val_split, val_set)):
        if horizon > ds.num_future:
            raise PctpError(
                f"{data / split}: horizon {horizon} exceeds the {ds.num_future} recorded future steps"
            )
    return horizon


def write_run_config(out, data, run, horizon, train_set, val_set, info, n_params, run_id: str) -> None:
    """``config.json`` of a new run (``pctp_sumo.training.runinfo.RunInfo``)."""
    record = RunRecord(
        horizon=horizon,
        num_history=run.train.num_history,
        seed=run.train.seed,
        data=str(data.resolve()),
        data_caches={"train": train_set.folder.name, "val": val_set.folder.name},
        world_size=info.world_size,
        device=str(info.device.type),
        precision_used=resolve_precision(run.train.precision, info.device),
        num_parameters=n_params,
        versions=versions(),
        command=" ".join(sys.argv),
        run_id=run_id,
    )
    write_run_info(out, run, record)


def open_data(data: Path, run: RunConfig, info: D.DistInfo, progress: bool) -> tuple[SceneCache, SceneCache]:
    """Rank 0 builds the caches, then every rank opens its own lazy view."""
    t = run.train
    kw = dict(workers=t.cache_workers or None)

    def build() -> None:
        for split in ("train", t.val_split):
            open_split(data, split, t.num_history, progress=progress, **kw)

    D.on_main(info, build, "building the feature caches")
    return (
        open_split(data, "train", t.num_history, **kw),
        open_split(data, t.val_split, t.num_history, **kw),
    )
