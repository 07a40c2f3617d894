"""``RUN/config.json`` as a typed ``RunInfo``: the one place that reads a run folder's record.

``pctp-sumo train`` writes config.json when a run starts: the resolved ``RunConfig`` (``model``,
``train``, ``preset``) plus what the run was made from (dataset path and its feature-cache names,
horizon, history length, seed, process count, versions, command line). Everything that later needs
it (resume, eval, viz, sweep) goes through ``read_run_info``, so a missing, unreadable, edited or
garbage file is one ``PctpError`` naming it, never a ``KeyError`` deep in the caller.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from pctp_sumo.config import load_dataclass
from pctp_sumo.constants import BEST_CHECKPOINT, CHECKPOINT_DIR, LAST_CHECKPOINT, RUN_CONFIG_FILE
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import read_text
from pctp_sumo.training.config import RunConfig, run_config_from_dict


@dataclass(frozen=True)
class _Record:
    """config.json's keys besides the RunConfig (types checked by ``load_dataclass``)."""

    horizon: int
    num_history: int
    seed: int
    data: str | None = None
    data_caches: dict[str, str] = field(default_factory=dict)
    world_size: int = 1
    device: str = "cpu"
    num_parameters: int = 0
    versions: dict[str, str] = field(default_factory=dict)
    command: str = ""

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.num_history < 1:
            raise ValueError(f"horizon and num_history must be >= 1, got {self.horizon}, {self.num_history}")


_RUN_KEYS = ("model", "train", "preset")


@dataclass(frozen=True)
class RunInfo:
    """A run folder's config.json, typed. ``path`` is the file it was read from."""

    path: Path
    run: RunConfig
    horizon: int
    num_history: int
    seed: int
    data: Path | None
    data_caches: dict[str, str]
    world_size: int
    device: str
    num_parameters: int
    versions: dict[str, str]
    command: str

    @property
    def run_dir(self) -> Path:
        return self.path.parent

    @property
    def method(self) -> str:
        return self.run.model.method

    def checkpoint(self, which: str = "best") -> Path:
        """Path of the run's best (or last) checkpoint; PctpError if the run has none."""
        return checkpoint_path(self.run_dir, which)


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
    missing = [k for k in ("model", "horizon", "num_history", "seed") if k not in data]
    if missing:
        raise PctpError(f"{path}: missing key {missing[0]!r}; not a config.json written by `pctp-sumo train`")
    run = run_config_from_dict({k: data[k] for k in _RUN_KEYS if k in data}, source)
    record_keys = set(_Record.__dataclass_fields__)
    rec = load_dataclass(_Record, {k: v for k, v in data.items() if k in record_keys}, source)
    return RunInfo(
        path=path,
        run=run,
        horizon=rec.horizon,
        num_history=rec.num_history,
        seed=rec.seed,
        data=Path(rec.data) if rec.data else None,
        data_caches=rec.data_caches,
        world_size=rec.world_size,
        device=rec.device,
        num_parameters=rec.num_parameters,
        versions=rec.versions,
        command=rec.command,
    )
