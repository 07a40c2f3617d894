"""What a run checks and writes before its first step: refusals, the resumed config, the horizon,
and ``config.json`` (read back by ``pctp_sumo.training.runinfo``)."""

from __future__ import annotations

import dataclasses
import platform
import sys
from pathlib import Path

import numpy as np
import torch

from pctp_sumo import __version__
from pctp_sumo.config import to_dict
from pctp_sumo.constants import CHECKPOINT_DIR, RUN_CONFIG_FILE
from pctp_sumo.data.cache import SceneCache
from pctp_sumo.errors import PctpError
from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import LAST, write_json
from pctp_sumo.training.config import RunConfig, TrainConfig, config_changes
from pctp_sumo.training.precision import check_precision, resolve_precision
from pctp_sumo.training.runinfo import read_run_info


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
    if resume and not (ckpt_dir / LAST).is_file():
        raise PctpError(f"{ckpt_dir / LAST}: nothing to resume (no last checkpoint in {out})")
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


def resume_config(out: Path, config: str | Path | RunConfig | None, horizon: int | None, seed: int | None):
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


def resolve_horizon(data: Path, t: TrainConfig, train_set: SceneCache, val_set: SceneCache) -> int:
    horizon = t.horizon if t.horizon is not None else train_set.num_future
    for split, ds in (("train", train_set), (t.val_split, val_set)):
        if horizon > ds.num_future:
            raise PctpError(
                f"{data / split}: horizon {horizon} exceeds the {ds.num_future} recorded future steps"
            )
    return horizon


def write_run_config(out, data, run, horizon, train_set, val_set, info, n_params) -> None:
    write_json(
        out / RUN_CONFIG_FILE,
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
            "versions": versions(),
            "command": " ".join(sys.argv),
        },
    )
