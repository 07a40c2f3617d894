"""Hand-made AV2-layout scenarios written with plain pyarrow + json (the schema av2's loaders read),
shared (through the fixtures of ``conftest.py``) by the data, trainer and fault tests;
``test_data_reader.py`` checks that the real ``av2`` loaders accept them.

Each scenario: two parallel +x lanes (101 with right neighbour 102, 102 with a successor outside the
map, 103 after 101 without a ``centerline`` key), one crosswalk, and tracks
``AV`` (ego, 110 steps), ``1`` focal, ``2`` scored, ``3`` pedestrian (steps 10-79), ``4`` static
(0-11), ``5`` seen only in the future (60-109: not an agent), ``6`` seen in the history but not at
t=49 (0-40 and 55-80: an agent without a future target).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

T = 110


def _pt(x: float, y: float) -> dict:
    return {"x": float(x), "y": float(y), "z": 0.0}


def _lane(lid, y_left, y_right, x0, x1, *, succ=(), pred=(), left=None, right=None, centerline=True):
    d = {
        "id": lid,
        "is_intersection": lid == 103,
        "lane_type": "VEHICLE" if lid != 102 else "BUS",
        "left_lane_boundary": [_pt(x, y_left) for x in np.linspace(x0, x1, 5)],
        "right_lane_boundary": [_pt(x, y_right) for x in np.linspace(x0, x1, 5)],
        "left_lane_mark_type": "DOUBLE_SOLID_YELLOW",
        "right_lane_mark_type": "DASHED_WHITE",
        "predecessors": list(pred),
        "successors": list(succ),
        "left_neighbor_id": left,
        "right_neighbor_id": right,
    }
    if centerline:
        d["centerline"] = [_pt(x, (y_left + y_right) / 2) for x in np.linspace(x0, x1, 10)]
    return d


def map_json() -> dict:
    lanes = [
        _lane(101, 1.75, -1.75, -50, 150, right=102, succ=[103]),
        _lane(102, -1.75, -5.25, -50, 150, left=101, succ=[999]),
        _lane(103, 1.75, -1.75, 150, 200, pred=[101], centerline=False),
    ]
    return {
        "lane_segments": {str(d["id"]): d for d in lanes},
        "drivable_areas": {
            "7": {
                "id": 7,
                "area_boundary": [_pt(-50, -5.25), _pt(200, -5.25), _pt(200, 1.75), _pt(-50, 1.75)],
            }
        },
        "pedestrian_crossings": {
            "9": {"id": 9, "edge1": [_pt(60, -5.25), _pt(60, 1.75)], "edge2": [_pt(63, -5.25), _pt(63, 1.75)]}
        },
    }


def _track(tid, otype, cat, steps, x0, y0, vx, vy=0.0, yaw_rate=0.0):
    steps = np.asarray(steps)
    t = steps / 10.0
    heading = np.arctan2(vy, vx) + yaw_rate * t
    speed = np.hypot(vx, vy)
    if yaw_rate:
        h0 = heading[0] - yaw_rate * t[0]
        x = x0 + speed / yaw_rate * (np.sin(heading) - np.sin(h0))
        y = y0 - speed / yaw_rate * (np.cos(heading) - np.cos(h0))
    else:
        x, y = x0 + vx * t, y0 + vy * t
    return {
        "track_id": [tid] * len(steps),
        "object_type": [otype] * len(steps),
        "object_category": [cat] * len(steps),
        "timestep": steps.tolist(),
        "position_x": x.tolist(),
        "position_y": y.tolist(),
        "heading": heading.tolist(),
        "velocity_x": (speed * np.cos(heading)).tolist(),
        "velocity_y": (speed * np.sin(heading)).tolist(),
    }


def scenario_table(sid: str, rng: np.random.Generator, num_timestamps: int = T) -> pa.Table:
    v = float(rng.uniform(4, 14))
    yaw = float(rng.choice([0.0, 0.0, 0.15, -0.15]))
    all_steps = np.arange(num_timestamps)
    tracks = [
        _track("AV", "vehicle", 1, all_steps, -20, 0, v * 0.9),
        _track("1", "vehicle", 3, all_steps, 0, -3.5, v, yaw_rate=yaw),
        _track("2", "vehicle", 2, all_steps, 10, 0, v * 1.1),
        _track("3", "pedestrian", 1, all_steps[10:80], 61, -5, 0.0, 1.2),
        _track("4", "static", 0, all_steps[:12], 30, 3, 0.0),
        _track("5", "vehicle", 1, all_steps[60:], 100, -3.5, -5.0),
        _track("6", "cyclist", 1, np.r_[all_steps[:41], all_steps[55:81]], -10, 2, 3.0),
    ]
    cols = {k: sum((tr[k] for tr in tracks), []) for k in tracks[0]}
    n = len(cols["track_id"])
    order = sorted(range(n), key=lambda i: (cols["track_id"][i], cols["timestep"][i]))
    cols = {k: [v_[i] for i in order] for k, v_ in cols.items()}
    start = 1_000_000_000
    return pa.table(
        {
            "observed": pa.array([t < 50 for t in cols["timestep"]], pa.bool_()),
            "track_id": pa.array(cols["track_id"], pa.string()),
            "object_type": pa.array(cols["object_type"], pa.string()),
            "object_category": pa.array(cols["object_category"], pa.int64()),
            "timestep": pa.array(cols["timestep"], pa.int64()),
            "position_x": pa.array(cols["position_x"], pa.float64()),
            "position_y": pa.array(cols["position_y"], pa.float64()),
            "heading": pa.array(cols["heading"], pa.float64()),
            "velocity_x": pa.array(cols["velocity_x"], pa.float64()),
            "velocity_y": pa.array(cols["velocity_y"], pa.float64()),
            "scenario_id": pa.array([sid] * n, pa.string()),
            "start_timestamp": pa.array([float(start)] * n, pa.float64()),
            "end_timestamp": pa.array([float(start + (num_timestamps - 1) * 100_000_000)] * n, pa.float64()),
            "num_timestamps": pa.array([num_timestamps] * n, pa.int64()),
            "focal_track_id": pa.array(["1"] * n, pa.string()),
            "city": pa.array(["sumotown"] * n, pa.string()),
        }
    )


def write_scenario(split_dir: Path, sid: str, rng: np.random.Generator) -> Path:
    d = Path(split_dir) / sid
    d.mkdir(parents=True, exist_ok=True)
    pq.write_table(scenario_table(sid, rng), d / f"scenario_{sid}.parquet")
    (d / f"log_map_archive_{sid}.json").write_text(json.dumps(map_json()))
    return d


def write_dataset(root: Path, counts: dict[str, int] | None = None, seed: int = 0) -> Path:
    """A dataset folder ``root/<split>/<id>/`` with ``counts`` scenarios per split."""
    rng = np.random.default_rng(seed)
    for split, n in (counts or {"train": 4, "val": 2}).items():
        for i in range(n):
            write_scenario(Path(root) / split, f"{split}{i:04d}", rng)
    return Path(root)
