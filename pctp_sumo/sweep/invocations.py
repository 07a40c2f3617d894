"""``<runs>/sweep_log.json``: the wall time of each ``sweep`` invocation, the study's measured cost.

A damaged log (not JSON, or entries that are not invocations) never stops a sweep or its report: the
readable entries are kept, the next invocation rewrites the log with them and marks that earlier ones
were lost (``lost_earlier``), and the report says so instead of summing a guess.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pctp_sumo.constants import SWEEP_LOG_FILE
from pctp_sumo.fileio import atomic_write


@dataclass(frozen=True)
class SweepLog:
    """The readable invocations (each with ``started``, ``wall_seconds``, ``cells_run``, ``workers``)
    and whether any were lost to damage."""

    invocations: list[dict[str, Any]]
    lost_earlier: bool


def _valid(entry: Any) -> bool:
    if not isinstance(entry, dict) or not isinstance(entry.get("started"), str):
        return False
    wall = entry.get("wall_seconds")
    return isinstance(wall, (int, float)) and not isinstance(wall, bool) and math.isfinite(wall) and wall >= 0


def read_sweep_log(runs: Path) -> SweepLog | None:
    """The log in ``runs`` (None if there is none)."""
    path = runs / SWEEP_LOG_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return SweepLog([], True)
    entries = data.get("invocations") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        return SweepLog([], True)
    kept = [e for e in entries if _valid(e)]
    return SweepLog(kept, len(kept) < len(entries) or bool(data.get("lost_earlier")))


def append_invocation(runs: Path, entry: dict[str, Any]) -> None:
    """Add one invocation to the log in ``runs`` (rewritten atomically)."""
    old = read_sweep_log(runs) or SweepLog([], False)
    runs.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {"invocations": [*old.invocations, entry]}
    if old.lost_earlier:
        data["lost_earlier"] = True
    atomic_write(runs / SWEEP_LOG_FILE, json.dumps(data, indent=2))
