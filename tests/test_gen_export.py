"""The AV2 writer: hand-built scenarios and maps must load with the real av2 package, unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
from av2.map.map_api import ArgoverseStaticMap

from pctp_sumo.scenarios.export import SCHEMA, write_scenario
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


def _track(tid: str, otype: ObjectType, cat: TrackCategory, steps: range, y: float) -> Track:
    t = np.arange(steps.start, steps.stop)
    pos = np.stack([t * 1.0, np.full(len(t), y)], axis=1)
    return Track(tid, otype, cat, t, pos, np.zeros(len(t)), np.tile([10.0, 0.0], (len(t), 1)))


def _scenario() -> Scenario:
    return Scenario(
        scenario_id="0a1b2c3d-0000-5000-8000-000000000001",
        tracks=[
            _track("AV", ObjectType.VEHICLE, TrackCategory.UNSCORED_TRACK, range(0, 110), 0.0),
            _track("12", ObjectType.VEHICLE, TrackCategory.FOCAL_TRACK, range(0, 110), 3.5),
            _track("3", ObjectType.PEDESTRIAN, TrackCategory.UNSCORED_TRACK, range(10, 80), 8.0),
            _track("7", ObjectType.CYCLIST, TrackCategory.TRACK_FRAGMENT, range(100, 110), 5.0),
        ],
        focal_track_id="12",
        city_name="grid",
        start_timestamp_ns=3_000_000_000,
        num_timestamps=110,
    )


def _map() -> StaticMap:
    xs = np.array([[-50.0, 0.0], [150.0, 0.0]])
    lanes = {}
    for lid, y in ((101, 1.75), (102, -1.75)):
        c = xs + [0, y]
        lanes[lid] = LaneSegment(
            id=lid,
            is_intersection=lid == 102,
            lane_type=LaneType.VEHICLE,
            left_boundary=c + [0, 1.75],
            right_boundary=c - [0, 1.75],
            centerline=c,
            left_mark_type=LaneMarkType.DOUBLE_SOLID_YELLOW,
            right_mark_type=LaneMarkType.DASHED_WHITE,
            successors=[999] if lid == 102 else [],
            right_neighbor_id=102 if lid == 101 else None,
            left_neighbor_id=101 if lid == 102 else None,
        )
    area = DrivableArea(7, np.array([[-50, -3.5, 0], [150, -3.5, 0], [150, 3.5, 0], [-50, 3.5, 0]], float))
    cross = PedestrianCrossing(
        9, np.array([[60, -3.5, 0], [60, 3.5, 0]], float), np.array([[63, -3.5, 0], [63, 3.5, 0]], float)
    )
    return StaticMap(lanes, {7: area}, {9: cross})


def test_written_scenario_loads_with_av2(tmp_path: Path) -> None:
    sc = _scenario()
    folder = write_scenario(tmp_path / "train", sc, _map())
    sid = sc.scenario_id
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"log_map_archive_{sid}.json", f"scenario_{sid}.parquet"]
    assert not [p for p in (tmp_path / "train").iterdir() if p.name.startswith(".")]

    table = pq.read_table(folder / f"scenario_{sid}.parquet")
    assert table.schema.equals(SCHEMA)
    ids = table.column("track_id").to_pylist()
    steps = table.column("timestep").to_pylist()
    assert list(zip(ids, steps)) == sorted(zip(ids, steps))

    loaded = load_argoverse_scenario_parquet(folder / f"scenario_{sid}.parquet")
    assert loaded.scenario_id == sid and loaded.focal_track_id == "12" and loaded.city_name == "grid"
    assert len(loaded.timestamps_ns) == 110
    assert loaded.timestamps_ns[0] == 3_000_000_000
    assert loaded.timestamps_ns[-1] == 3_000_000_000 + 109 * 100_000_000
    by_id = {t.track_id: t for t in loaded.tracks}
    assert set(by_id) == {"AV", "12", "3", "7"}
    assert by_id["12"].category.value == 3 and by_id["12"].object_type.value == "vehicle"
    assert by_id["3"].object_type.value == "pedestrian" and len(by_id["3"].object_states) == 70
    st = by_id["3"].object_states[0]
    assert st.timestep == 10 and st.observed and st.position == (10.0, 8.0) and st.velocity == (10.0, 0.0)
    assert not by_id["7"].object_states[-1].observed

    amap = ArgoverseStaticMap.from_json(folder / f"log_map_archive_{sid}.json")
    assert set(amap.vector_lane_segments) == {101, 102}
    assert amap.lane_is_in_intersection(102) and not amap.lane_is_in_intersection(101)
    assert amap.get_lane_segment_right_neighbor_id(101) == 102
    assert amap.get_lane_segment_successor_ids(102) == [999]
    assert amap.vector_lane_segments[101].left_mark_type.value == "DOUBLE_SOLID_YELLOW"
    assert len(amap.get_scenario_ped_crossings()) == 1
    assert amap.vector_drivable_areas[7].xyz.shape == (5, 3)
    np.testing.assert_allclose(amap.get_lane_segment_centerline(101)[:, 1], 1.75)


def test_scenario_id_with_underscore_is_refused(tmp_path: Path) -> None:
    sc = _scenario()
    bad = Scenario("a_b", sc.tracks, sc.focal_track_id, sc.city_name, 0, 110)
    with pytest.raises(ValueError, match="_"):
        write_scenario(tmp_path, bad, _map())
    assert not list(tmp_path.iterdir())
