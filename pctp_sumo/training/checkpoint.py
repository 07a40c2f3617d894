"""Checkpoints and run-folder files, written atomically (temporary name, then ``os.replace``).

A checkpoint holds only tensors, numbers, strings and containers of them, so that it loads with
``torch.load(..., weights_only=True)``: model/optimizer/scheduler state dicts, the completed epoch
count, the optimizer step, the best val metric so far, and the torch RNG state at the end of that epoch
(which is what makes a resumed run continue the same curve).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.constants import BEST_CHECKPOINT, LAST_CHECKPOINT
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_write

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
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: _fmt(v) for k, v in row.items()})
    atomic_write_bytes(path, buf.getvalue().encode())


def _fmt(v: Any) -> Any:
    return f"{v:.6g}" if isinstance(v, float) else v


def read_log_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
