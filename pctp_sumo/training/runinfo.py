"""``RUN/config.json`` as one type, ``RunInfo``: written once when a run starts and read back by
everything that later needs it (resume, eval, viz, sweep).

The file holds the resolved ``RunConfig`` (``model``, ``train`` with the horizon in 0.1 s steps,
``preset``) and the ``RunRecord``: what the run was made from and on (dataset path and its
feature-cache names, horizon, history length, seed, process count, device, precision, versions,
command line). ``write_run_info`` and ``read_run_info`` are the only writer and reader, so a
missing, unreadable, edited or garbage file is one ``PctpError`` naming it, never a ``KeyError``
deep in a caller.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from pctp_sumo.config import load_dataclass, to_dict
from pctp_sumo.constants import BEST_CHECKPOINT, CHECKPOINT_DIR, LAST_CHECKPOINT, RUN_CONFIG_FILE
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_write, read_text
from pctp_sumo.training.config import RunConfig, run_config_from_dict


@dataclass(frozen=True)
class RunRecord:
    """config.json's keys besides the RunConfig. ``horizon``/``num_history`` in 0.1 s steps;
    ``data``: the dataset folder (absolute); ``data_caches``: split → feature-cache folder name (a
    key over the scenario files, so a changed dataset is noticed on resume); ``precision_used``: what
    ``train.precision`` resolved to on ``device``."""

    horizon: int
    num_history: int
    seed: int
    data: str | None = None
    data_caches: dict[str, str] = field(default_factory=dict)
    world_size: int = 1
    device: str = "cpu"
    precision_used: str = ""
    num_parameters: int = 0
    versions: dict[str, str] = field(default_factory=dict)
    command: str = ""
    run_id: str = ""  # written by train at a run's start; empty in runs made before run ids were kept
    resumed: tuple[dict[str, Any], ...] = ()  # per extending resume: train setting → [before, after]

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.num_history < 1:
            raise ValueError(f"horizon and num_history must be >= 1, got {self.horizon}, {self.num_history}")


_RUN_KEYS = ("model", "train", "preset")
_REQUIRED = ("model", "horizon", "num_history", "seed")


@dataclass(frozen=True)
class RunInfo:
    """A run folder's config.json, typed. ``path`` is the file it was read from or written to."""

    path: Path
    run: RunConfig
    record: RunRecord

    @property
    def run_dir(self) -> Path:
        return self.path.parent

    @property
    def method(self) -> str:
        return self.run.model.method

    @property
    def horizon(self) -> int:
        return self.record.horizon

    @property
    def num_history(self) -> int:
        return self.record.num_history

    @property
    def seed(self) -> int:
        return self.record.seed

    @property
    def data(self) -> Path | None:
        return Path(self.record.data) if self.record.data else None

    @property
    def data_caches(self) -> dict[str, str]:
        return self.record.data_caches

    @property
    def world_size(self) -> int:
        return self.record.world_size

    @property
    def device(self) -> str:
        return self.record.device

    @property
    def num_parameters(self) -> int:
        return self.record.num_parameters

    @property
    def versions(self) -> dict[str, str]:
        return self.record.versions

    @property
    def command(self) -> str:
        return self.record.command

    @property
    def run_id(self) -> str:
        return self.record.run_id

    def checkpoint(self, which: str = "best") -> Path:
        """Path of the run's best (or last) checkpoint; PctpError if the run has none."""
        return checkpoint_path(self.run_dir, which)

    def to_json(self) -> dict:
        return {**to_dict(self.run), **to_dict(self.record)}


def run_config_path(run_dir: str | Path) -> Path:
    return Path(run_dir) / RUN_CONFIG_FILE


def checkpoint_path(run_dir: str | Path, which: str = "best") -> Path:
    """``RUN/checkpoints/best.pt`` (or ``last.pt``); PctpError if the folder or the file is missing."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise PctpError(f"{run_dir}: no such run folder")
    path = run_dir / CHECKPOINT_DIR / (BEST_CHECKPOINT if which == "best" else LAST_CHECKPOINT)
    if not path.is_file():
        raise PctpError(
            f"{run_dir}: no checkpoint (expected {CHECKPOINT_DIR}/{path.name}); train the run first"
        )
    return path


def write_run_info(run_dir: str | Path, run: RunConfig, record: RunRecord) -> RunInfo:
    """Write ``RUN/config.json`` (atomically, flushed to disk) and return it as read back."""
    info = RunInfo(run_config_path(run_dir), run, record)
    atomic_write(info.path, (json.dumps(info.to_json(), indent=2) + "\n").encode(), fsync=True)
    return info


def read_run_info(run_dir: str | Path) -> RunInfo:
    """Read and check ``RUN/config.json``. Keys written by newer versions are ignored; a missing
    required key, a wrong type or an unknown model/train setting is a PctpError naming the file."""
    run_dir = Path(run_dir)
    path = run_config_path(run_dir)
    if not run_dir.is_dir():
        raise PctpError(f"{run_dir}: no such run folder")
    missing = f"missing; is {run_dir} a run folder written by `pctp-sumo train`?"
    text = read_text(path, "a run's config.json", missing)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise PctpError(f"{path}: not valid JSON: {e}") from None
    if not isinstance(data, dict):
        raise PctpError(f"{path}: must hold a JSON object, got {type(data).__name__}")
    source = str(path)
    absent = [k for k in _REQUIRED if k not in data]
    if absent:
        raise PctpError(f"{path}: missing key {absent[0]!r}; not a config.json written by `pctp-sumo train`")
    run = run_config_from_dict({k: data[k] for k in _RUN_KEYS if k in data}, source)
    record_keys = {f.name for f in fields(RunRecord)}
    record = load_dataclass(RunRecord, {k: v for k, v in data.items() if k in record_keys}, source)
    return RunInfo(path=path, run=run, record=record)
