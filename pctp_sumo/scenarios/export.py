"""Write scenarios in the Argoverse 2 motion-forecasting layout.

``<split>/<scenario_id>/scenario_<scenario_id>.parquet`` holds AV2's 16 columns with AV2's Arrow types,
one row per (track, observed step), rows sorted by track id then timestep (the av2 loader keeps file
order inside a track). ``log_map_archive_<scenario_id>.json`` holds the local map as av2's
``ArgoverseStaticMap.from_json`` reads it: dicts keyed by ``str(id)``, int ids, ``{"x","y","z"}`` points,
null neighbour ids present, drivable polygons left open.

Speed matters (hundreds of scenarios a second): Parquet is written with pyarrow directly and maps with
orjson; a network's lane records are turned into JSON-ready dicts once (``lane_record`` & co.) and a
scenario's map is then only a selection of them (``map_json_from_records``).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pyarrow as pa
import pyarrow.parquet as pq

from pctp_sumo.scenarios.types import (
    DrivableArea,
    LaneSegment,
    PedestrianCrossing,
    Scenario,
    StaticMap,
)

SCHEMA = pa.schema(
    [
        ("observed", pa.bool_()),
        ("track_id", pa.string()),
        ("object_type", pa.string()),
        ("object_category", pa.int64()),
        ("timestep", pa.int64()),
        ("position_x", pa.float64()),
        ("position_y", pa.float64()),
        ("heading", pa.float64()),
        ("velocity_x", pa.float64()),
        ("velocity_y", pa.float64()),
        ("scenario_id", pa.string()),
        ("start_timestamp", pa.float64()),
        ("end_timestamp", pa.float64()),
        ("num_timestamps", pa.int64()),
        ("focal_track_id", pa.string()),
        ("city", pa.string()),
    ]
)


def scenario_paths(split_dir: Path, scenario_id: str) -> tuple[Path, Path, Path]:
    """(folder, parquet, map json) of one scenario under ``<out>/<split>``."""
    folder = split_dir / scenario_id
    return (
        folder,
        folder / f"scenario_{scenario_id}.parquet",
        folder / f"log_map_archive_{scenario_id}.json",
    )


def scenario_table(scenario: Scenario) -> pa.Table:
    """The scenario as an Arrow table with AV2's schema, sorted by (track_id, timestep)."""
    if "_" in scenario.scenario_id:
        raise ValueError(f"scenario id {scenario.scenario_id!r} contains '_' (AV2 tools split on it)")
    tracks = sorted(scenario.tracks, key=lambda t: t.track_id)
    counts = np.array([len(t.timesteps) for t in tracks], dtype=np.int64)
    n = int(counts.sum())
    timestep = np.concatenate([np.asarray(t.timesteps, dtype=np.int64) for t in tracks])
    pos = np.concatenate([t.position for t in tracks]).astype(np.float64, copy=False)
    vel = np.concatenate([t.velocity for t in tracks]).astype(np.float64, copy=False)
    heading = np.concatenate([t.heading for t in tracks]).astype(np.float64, copy=False)
    # per-row strings by gathering per-track values (7x faster than a dictionary cast, measured)
    row_track = pa.array(np.repeat(np.arange(len(tracks), dtype=np.int32), counts))
    track_ids = pa.array([t.track_id for t in tracks], pa.string()).take(row_track)
    types = pa.array([t.object_type.value for t in tracks], pa.string()).take(row_track)
    category = np.repeat(np.array([int(t.category) for t in tracks], dtype=np.int64), counts)
    start = float(scenario.start_timestamp_ns)
    end = float(scenario.end_timestamp_ns)
    columns = [
        pa.array(timestep < scenario.num_observed),
        track_ids,
        types,
        pa.array(category),
        pa.array(timestep),
        pa.array(pos[:, 0]),
        pa.array(pos[:, 1]),
        pa.array(heading),
        pa.array(vel[:, 0]),
        pa.array(vel[:, 1]),
        pa.repeat(pa.scalar(scenario.scenario_id, pa.string()), n),
        pa.repeat(pa.scalar(start, pa.float64()), n),
        pa.repeat(pa.scalar(end, pa.float64()), n),
        pa.repeat(pa.scalar(scenario.num_timestamps, pa.int64()), n),
        pa.repeat(pa.scalar(scenario.focal_track_id, pa.string()), n),
        pa.repeat(pa.scalar(scenario.city_name, pa.string()), n),
    ]
    return pa.Table.from_arrays(columns, schema=SCHEMA)


def _points(a: np.ndarray) -> list[dict[str, float]]:
    """(P, 2|3) metres → AV2 point dicts, rounded to 1 cm as the AV2 release is."""
    a = np.round(np.asarray(a, dtype=np.float64), 2)
    if a.shape[1] == 2:
        return [{"x": x, "y": y, "z": 0.0} for x, y in a.tolist()]
    return [{"x": x, "y": y, "z": z} for x, y, z in a.tolist()]


def lane_record(lane: LaneSegment) -> dict[str, Any]:
    """One lane segment as the JSON object av2's ``LaneSegment.from_dict`` reads (plus ``centerline``)."""
    return {
        "id": int(lane.id),
        "is_intersection": bool(lane.is_intersection),
        "lane_type": lane.lane_type.value,
        "left_lane_boundary": _points(lane.left_boundary),
        "right_lane_boundary": _points(lane.right_boundary),
        "left_lane_mark_type": lane.left_mark_type.value,
        "right_lane_mark_type": lane.right_mark_type.value,
        "predecessors": [int(i) for i in lane.predecessors],
        "successors": [int(i) for i in lane.successors],
        "left_neighbor_id": None if lane.left_neighbor_id is None else int(lane.left_neighbor_id),
        "right_neighbor_id": None if lane.right_neighbor_id is None else int(lane.right_neighbor_id),
        "centerline": _points(lane.centerline),
    }


def area_record(area: DrivableArea) -> dict[str, Any]:
    return {"id": int(area.id), "area_boundary": _points(area.boundary)}


def crossing_record(crossing: PedestrianCrossing) -> dict[str, Any]:
    return {"id": int(crossing.id), "edge1": _points(crossing.edge1), "edge2": _points(crossing.edge2)}


def map_json_from_records(
    lanes: list[dict[str, Any]], areas: list[dict[str, Any]], crossings: list[dict[str, Any]]
) -> bytes:
    """Serialise already-built records (see ``lane_record``) as one AV2 map JSON document."""
    doc = {
        "pedestrian_crossings": {str(r["id"]): r for r in crossings},
        "lane_segments": {str(r["id"]): r for r in lanes},
        "drivable_areas": {str(r["id"]): r for r in areas},
    }
    return orjson.dumps(doc)


def map_json(static_map: StaticMap) -> bytes:
    """A ``StaticMap`` as AV2 map JSON bytes."""
    return map_json_from_records(
        [lane_record(lane) for _, lane in sorted(static_map.lane_segments.items())],
        [area_record(a) for _, a in sorted(static_map.drivable_areas.items())],
        [crossing_record(c) for _, c in sorted(static_map.pedestrian_crossings.items())],
    )


def write_scenario_files(folder: Path, scenario: Scenario, map_bytes: bytes) -> None:
    """Write the scenario's two files into ``folder`` (created; the caller makes the folder atomic)."""
    table = scenario_table(scenario)  # validates before anything touches the disk
    folder.mkdir(parents=True, exist_ok=True)
    sid = scenario.scenario_id
    pq.write_table(
        table,
        folder / f"scenario_{sid}.parquet",
        compression="lz4",  # LZ4_RAW: half the CPU of zstd here at the same size (measured)
        use_dictionary=["track_id", "object_type", "scenario_id", "focal_track_id", "city"],
        write_statistics=False,
    )
    (folder / f"log_map_archive_{sid}.json").write_bytes(map_bytes)


def write_scenario(split_dir: Path, scenario: Scenario, static_map: StaticMap | bytes) -> Path:
    """Write one scenario atomically to ``<split_dir>/<scenario_id>/``; return that folder.

    The files go into a hidden temporary folder that is renamed into place, so a reader (or a resumed
    job) never sees a half-written scenario.
    """
    map_bytes = static_map if isinstance(static_map, bytes) else map_json(static_map)
    folder = split_dir / scenario.scenario_id
    tmp = split_dir / f".tmp-{scenario.scenario_id}-{os.getpid()}"
    try:
        write_scenario_files(tmp, scenario, map_bytes)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder
