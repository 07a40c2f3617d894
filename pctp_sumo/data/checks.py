"""What a scenario table must satisfy before its states are used, each failure a PctpError naming the file.

- ``num_timestamps`` is one whole number per file in [1, ``MAX_WINDOW_STEPS``] (features allocate
  tracks × timestamps);
- timesteps are whole numbers in [0, num_timestamps), one state per (track, timestep);
- a track has one object type and one category (two tracks sharing a ``track_id`` do not);
- positions, velocities and headings are finite, positions within ``MAX_POSITION_M`` of the origin
  and velocities below ``MAX_SPEED_MS`` (per axis) (AV2 city frames span kilometres, traffic tens of m/s).
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import numpy as np

from pctp_sumo.constants import MAX_WINDOW_STEPS
from pctp_sumo.errors import PctpError

MAX_POSITION_M: Final = 1e7  # 10,000 km: beyond any map frame
MAX_SPEED_MS: Final = 1e3  # 3,600 km/h: beyond any road user


def check_num_timestamps(path: Path, values: np.ndarray) -> int:
    """The file's one ``num_timestamps``."""
    v = np.unique(values)
    if len(v) != 1 or not np.isfinite(v[0]) or v[0] != np.round(v[0]) or not 1 <= v[0] <= MAX_WINDOW_STEPS:
        shown = ", ".join(str(x) for x in v[:3])
        raise PctpError(
            f"{path}: num_timestamps must be one whole number in [1, {MAX_WINDOW_STEPS}], got {shown}"
        )
    return int(v[0])


def check_timesteps(path: Path, ids: np.ndarray, raw: np.ndarray, num_timestamps: int) -> np.ndarray:
    """The timesteps as int64; ``ids``/``raw`` sorted by (track, timestep)."""
    t = np.asarray(raw)
    if t.dtype.kind == "f":
        bad = ~np.isfinite(t) | (t != np.round(t))
        if bad.any():
            raise PctpError(f"{path}: timestep {float(t[np.flatnonzero(bad)[0]])} is not a whole number")
    if t.min() < 0 or t.max() >= num_timestamps:
        raise PctpError(f"{path}: timestep outside [0, {num_timestamps})")
    t = t.astype(np.int64)
    dup = np.flatnonzero((ids[1:] == ids[:-1]) & (t[1:] == t[:-1]))
    if len(dup):
        i = int(dup[0])
        raise PctpError(
            f"{path}: {len(dup)} duplicated (track, timestep) state(s) (first: track {str(ids[i])!r}, "
            f"timestep {int(t[i])})"
        )
    return t


def check_track_kinds(path: Path, ids: np.ndarray, starts: np.ndarray, kinds: dict[str, np.ndarray]) -> None:
    """Each track's ``object_type`` and ``object_category`` are the same in all its rows."""
    track_of_row = np.cumsum(np.isin(np.arange(len(ids)), starts)) - 1
    for name, values in kinds.items():
        first = values[starts][track_of_row]
        bad = np.flatnonzero(first != values)
        if len(bad):
            tid = str(ids[int(bad[0])])
            raise PctpError(f"{path}: track {tid!r} has more than one {name} (two tracks share its id?)")


def check_magnitudes(
    path: Path, ids: np.ndarray, t: np.ndarray, position: np.ndarray, velocity: np.ndarray
) -> None:
    """Positions and velocities of a plausible size (finiteness is checked before)."""
    for name, values, limit, unit in (
        ("position", position, MAX_POSITION_M, "m from the origin"),
        ("velocity", velocity, MAX_SPEED_MS, "m/s"),
    ):
        bad = np.flatnonzero(np.abs(values).max(axis=1) > limit)  # per axis: no overflow on huge values
        if len(bad):
            i = int(bad[0])
            raise PctpError(
                f"{path}: {name} beyond {limit:g} {unit} in {len(bad)} state(s) "
                f"(first: track {str(ids[i])!r}, timestep {int(t[i])})"
            )
