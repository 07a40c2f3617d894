"""Checkpoints and run-folder files, written atomically (temporary name, then ``os.replace``).

A checkpoint holds only tensors, numbers, strings and containers of them, so that it loads with
``torch.load(..., weights_only=True)``: model/optimizer/scheduler state dicts, the completed epoch
count, the optimizer step, the best val metric so far, and the torch RNG state at the end of that epoch
(which is what makes a resumed run continue the same curve), and the id of the run that wrote it.

An epoch is committed by ``commit_epoch`` in a fixed order: ``best.pt`` (on a new best) first, then
``last.pt``, then ``log.csv``. ``last.pt`` is the commit point: a kill before it leaves the previous
epoch's ``last.pt``, and the resumed run redoes the epoch and rewrites ``best.pt`` with the same
content; a kill after it leaves at most a stale ``log.csv``, which ``settle_resume`` rewrites from the
log rows that ``last.pt`` carries. So a run killed at any moment resumes to the files of an
uninterrupted run.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.constants import (
    BEST_CHECKPOINT,
    CHECKPOINT_DIR,
    LAST_CHECKPOINT,
    RUN_CONFIG_FILE,
    RUN_LOG_FILE,
)
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_write, is_disk_full

LAST, BEST = LAST_CHECKPOINT, BEST_CHECKPOINT


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Run-folder files are flushed to disk: a checkpoint must survive a power cut."""
    atomic_write(path, data, fsync=True)


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise PctpError(f"{path}: checkpoint not found") from None
    except Exception as e:  # a truncated or foreign file: unpickling errors of several kinds
        raise PctpError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None


def write_json(path: Path, data: Any) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=False) + "\n").encode())


def write_log_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """The whole per-epoch log, rewritten each epoch (columns: union over rows, first-seen order)."""
    atomic_write_bytes(path, _log_csv_text(rows).encode())


def _log_csv_text(rows: list[dict[str, Any]]) -> str:
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: _fmt(v) for k, v in row.items()})
    return buf.getvalue()


def _fmt(v: Any) -> Any:
    return f"{v:.6g}" if isinstance(v, float) else v


def read_log_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def commit_epoch(out: Path, ckpt: dict[str, Any], improved: bool, rows: list[dict[str, Any]] | None) -> None:
    """Write one finished epoch: ``best.pt`` if ``improved``, then ``last.pt``, then ``log.csv`` (the
    order the module's docstring explains); ``rows=None``: a mid-epoch ``last.pt`` alone. A full disk
    is a PctpError saying what was kept."""
    ckpt_dir = out / CHECKPOINT_DIR
    try:
        if improved:
            save_checkpoint(ckpt_dir / BEST, ckpt)
        save_checkpoint(ckpt_dir / LAST, ckpt)
        if rows is not None:
            write_log_csv(out / RUN_LOG_FILE, rows)
    except OSError as e:
        if not is_disk_full(e):
            raise
        kept = (
            "the checkpoints written before are kept: free some space and rerun with --resume"
            if (ckpt_dir / LAST).is_file()
            else "no checkpoint was kept: free some space and rerun the same command"
        )
        raise PctpError(
            f"{ckpt_dir}: disk full while writing epoch {ckpt['epoch']}'s checkpoint "
            f"({e.strerror or e}); {kept}"
        ) from None


def check_run_id(path: Path, ckpt: dict[str, Any], run_id: str) -> None:
    """A checkpoint must come from the run whose ``config.json`` records ``run_id`` (runs made before
    run ids were kept have none on either side)."""
    theirs = ckpt.get("run_id", "")
    if theirs != run_id:
        raise PctpError(
            f"{path}: a checkpoint of another run (run id {theirs or 'none'}, config.json has "
            f"{run_id or 'none'}); resume a run only from its own last.pt"
        )


def settle_resume(out: Path, ckpt: dict[str, Any]) -> None:
    """Before a resumed run goes on: drop the temporary files a killed writer left in the run folder,
    and rewrite ``log.csv`` from ``last.pt``'s rows if a kill came between the two."""
    for folder in (out, out / CHECKPOINT_DIR):
        for name in (LAST, BEST, RUN_LOG_FILE, RUN_CONFIG_FILE):
            for stale in folder.glob(f".{name}.tmp-*"):
                with contextlib.suppress(OSError):
                    stale.unlink()
    rows, log = list(ckpt.get("log", [])), out / RUN_LOG_FILE
    if rows and (not log.is_file() or log.read_text() != _log_csv_text(rows)):
        write_log_csv(log, rows)


@contextlib.contextmanager
def run_lock(out: Path) -> Iterator[None]:
    """Hold ``<out>/.lock`` while a run trains, so that a second ``train`` on the same run folder stops
    with a clear error instead of interleaving its checkpoints with the first one's."""
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / ".lock", os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise PctpError(f"run folder {out} is in use by another pctp-sumo train") from None
        yield
    finally:
        os.close(fd)
