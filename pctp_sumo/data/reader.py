"""Read scenarios in the Argoverse 2 motion-forecasting layout (ours or real AV2) into
``pctp_sumo.scenarios.types``.

Layout: ``<root>/<split>/<scenario_id>/scenario_<scenario_id>.parquet`` plus
``log_map_archive_<scenario_id>.json`` (real AV2 names the map the same way in MF). Parquet goes
through pyarrow straight into numpy and the map through orjson, with no per-state Python objects,
because feature building has a budget of a few milliseconds per scenario.

Track order is ``track_id`` string order, as ``av2.datasets.motion_forecasting.scenario_serialization``
gives it; lane segments keep the file's order, as ``ArgoverseStaticMap`` does. A file that is missing,
unreadable or lacks a required column raises ``PctpError`` naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson
import pyarrow as pa
import pyarrow.parquet as pq

from pctp_sumo.constants import AV2_HISTORY_STEPS, map_file, scenario_file
from pctp_sumo.data.checks import check_magnitudes, check_num_timestamps, check_timesteps, check_track_kinds
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.types import (
    DrivableArea,
    LaneMarkType,
    LaneSegment,
    LaneType,
    ObjectType,
    PedestrianCrossing,
    Scenario,
    StaticMap,
    Track,
    TrackCategory,
)

_COLUMNS = (
    "track_id",
    "object_type",
    "object_category",
    "timestep",
    "position_x",
    "position_y",
    "heading",
    "velocity_x",
    "velocity_y",
    "scenario_id",
    "start_timestamp",
    "num_timestamps",
    "focal_track_id",
    "city",
)
# Columns converted to numbers; a string column here is not AV2 (and numpy would fail on it deep inside).
_NUMERIC_COLUMNS = tuple(
    c for c in _COLUMNS if c not in ("track_id", "object_type", "scenario_id", "focal_track_id", "city")
)
_OBJECT_TYPES = {t.value: t for t in ObjectType}
_LANE_TYPES = {t.value: t for t in LaneType}
_MARK_TYPES = {t.value: t for t in LaneMarkType}


@dataclass(frozen=True)
class ScenarioFiles:
    """The two files of one scenario folder."""

    scenario_id: str
    parquet: Path
    map_json: Path


def list_scenarios(root: str | Path, split: str) -> list[ScenarioFiles]:
    """Scenario folders of ``<root>/<split>``, sorted by id; PctpError if there are none."""
    split_dir = Path(root) / split
    if not split_dir.is_dir():
        raise PctpError(f"{split_dir}: no such split folder (expected <data>/{split}/<scenario_id>/)")
    out = []
    for d in sorted(p for p in split_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        sid = d.name
        parquet, map_json = d / scenario_file(sid), d / map_file(sid)
        if not parquet.is_file():
            continue  # not a scenario folder (e.g. a cache or a half-written export)
        if not map_json.is_file():
            raise PctpError(f"{map_json}: map file missing for scenario {sid}")
        out.append(ScenarioFiles(sid, parquet, map_json))
    if not out:
        raise PctpError(f"{split_dir}: no scenarios (expected <id>/scenario_<id>.parquet folders)")
    return out


def read_scenario(path: str | Path, num_observed: int = AV2_HISTORY_STEPS) -> Scenario:
    """Read ``scenario_<id>.parquet`` into a ``Scenario`` (tracks sorted by id, states by timestep)."""
    path = Path(path)
    try:
        # One thread: feature building runs one scenario per process, in parallel over scenarios.
        with pq.ParquetFile(path) as f:
            table = f.read(columns=list(_COLUMNS), use_threads=False)
        missing = [c for c in _COLUMNS if c not in table.column_names]
        if missing:  # read() skips absent columns silently
            raise KeyError(missing[0])
        table = table.sort_by([("track_id", "ascending"), ("timestep", "ascending")])
    except KeyError as e:
        raise PctpError(f"{path}: missing AV2 column {e.args[0]!r}") from None
    except (OSError, pa.ArrowException) as e:
        raise PctpError(f"{path}: not a readable scenario Parquet file: {e}") from None
    if table.num_rows == 0:
        raise PctpError(f"{path}: scenario has no rows")
    for name in _NUMERIC_COLUMNS:
        t = table.schema.field(name).type
        if not (pa.types.is_integer(t) or pa.types.is_floating(t)):
            raise PctpError(f"{path}: column {name!r} holds {t}, not numbers")
    try:
        col = {name: table.column(name).to_numpy() for name in _COLUMNS}
    except (pa.ArrowException, ValueError) as e:
        raise PctpError(f"{path}: bad column: {e}") from None
    # Rows are sorted by (track_id, timestep) in Arrow (byte order = av2's string order).
    ids = col["track_id"]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    bounds = np.r_[starts, len(ids)]
    track_ids = ids[starts]
    check_track_kinds(
        path, ids, starts, {"object_type": col["object_type"], "object_category": col["object_category"]}
    )
    num_timestamps = check_num_timestamps(path, col["num_timestamps"])
    timestep = check_timesteps(path, ids, col["timestep"], num_timestamps)
    position = np.stack([col["position_x"], col["position_y"]], axis=1).astype(np.float64)
    velocity = np.stack([col["velocity_x"], col["velocity_y"]], axis=1).astype(np.float64)
    heading = col["heading"].astype(np.float64)
    for name, values in (("position", position), ("velocity", velocity), ("heading", heading)):
        bad = ~np.isfinite(values).reshape(len(ids), -1).all(1)  # one flag per state (row)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise PctpError(
                f"{path}: {name} is NaN or infinite in {int(bad.sum())} state(s) "
                f"(first: track {str(ids[row])!r}, timestep {int(timestep[row])})"
            )
    check_magnitudes(path, ids, timestep, position, velocity)
    obj_type, category = col["object_type"], col["object_category"]
    tracks = []
    for i, tid in enumerate(track_ids):
        a, b = bounds[i], bounds[i + 1]
        try:
            otype = _OBJECT_TYPES[str(obj_type[a])]
            cat = TrackCategory(int(category[a]))
        except (KeyError, ValueError, TypeError):
            raise PctpError(
                f"{path}: track {tid!r} has object_type {str(obj_type[a])!r} / category {category[a]}, "
                "not an AV2 value"
            ) from None
        tracks.append(Track(str(tid), otype, cat, timestep[a:b], position[a:b], heading[a:b], velocity[a:b]))
    return Scenario(
        scenario_id=str(col["scenario_id"][0]),
        tracks=tracks,
        focal_track_id=str(col["focal_track_id"][0]),
        city_name=str(col["city"][0]),
        start_timestamp_ns=int(col["start_timestamp"][0]),
        num_timestamps=num_timestamps,
        num_observed=num_observed,
    )


def _polylines(lines: list[list[dict]]) -> list[np.ndarray]:
    """Many JSON point lists → (P, 3) float64 arrays, built as one array and split into views (one
    numpy call per map instead of one per polyline)."""
    flat = np.array([(p["x"], p["y"], p["z"]) for line in lines for p in line], dtype=np.float64)
    flat = flat.reshape(-1, 3)
    return np.split(flat, np.cumsum([len(line) for line in lines])[:-1]) if lines else []


def _centerline(left: np.ndarray, right: np.ndarray, num: int = 10) -> np.ndarray:
    """Midline of two boundaries resampled to ``num`` points by arc length (AV2 maps without the
    ``centerline`` key; av2's ``compute_midpoint_line`` does the same with 10 points)."""

    def resample(line: np.ndarray) -> np.ndarray:
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
        if s[-1] <= 0:
            return np.repeat(line[:1], num, axis=0)
        u = np.linspace(0.0, s[-1], num)
        return np.stack([np.interp(u, s, line[:, k]) for k in range(3)], axis=1)

    return (resample(left) + resample(right)) / 2


def read_map(path: str | Path) -> StaticMap:
    """Read ``log_map_archive_<id>.json`` into a ``StaticMap`` (dict order kept)."""
    path = Path(path)
    try:
        data = orjson.loads(path.read_bytes())
    except OSError as e:
        raise PctpError(f"{path}: cannot read map: {e}") from None
    except orjson.JSONDecodeError as e:
        raise PctpError(f"{path}: not valid JSON: {e}") from None
    try:
        lane_dicts = list(data["lane_segments"].values())
        area_dicts = list(data["drivable_areas"].values())
        cross_dicts = list(data.get("pedestrian_crossings", {}).values())
        has_cl = [bool(d.get("centerline")) for d in lane_dicts]
        raw = [d[k] for d in lane_dicts for k in ("left_lane_boundary", "right_lane_boundary")]
        raw += [d["centerline"] for d, c in zip(lane_dicts, has_cl) if c]
        raw += [d["area_boundary"] for d in area_dicts]
        raw += [d[k] for d in cross_dicts for k in ("edge1", "edge2")]
        arrays = iter(_polylines(raw))
        bounds = [(next(arrays), next(arrays)) for _ in lane_dicts]
        centerlines = [next(arrays) if c else _centerline(*b) for c, b in zip(has_cl, bounds)]
        lanes = {}
        for d, (left, right), cl in zip(lane_dicts, bounds, centerlines):
            lanes[int(d["id"])] = LaneSegment(
                id=int(d["id"]),
                is_intersection=bool(d["is_intersection"]),
                lane_type=_LANE_TYPES[d["lane_type"]],
                left_boundary=left,
                right_boundary=right,
                centerline=cl,
                left_mark_type=_MARK_TYPES[d["left_lane_mark_type"]],
                right_mark_type=_MARK_TYPES[d["right_lane_mark_type"]],
                predecessors=[int(i) for i in d["predecessors"]],
                successors=[int(i) for i in d["successors"]],
                left_neighbor_id=d["left_neighbor_id"],
                right_neighbor_id=d["right_neighbor_id"],
            )
        areas = {int(d["id"]): DrivableArea(int(d["id"]), next(arrays)) for d in area_dicts}
        crossings = {
            int(d["id"]): PedestrianCrossing(int(d["id"]), next(arrays), next(arrays)) for d in cross_dicts
        }
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise PctpError(f"{path}: not an AV2 map ({type(e).__name__}: {e})") from None
    return StaticMap(lanes, areas, crossings)
