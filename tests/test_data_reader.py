"""The AV2-layout reader against the real av2 loaders, and its errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest

from pctp_sumo.data.reader import list_scenarios, read_map, read_scenario
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.types import ObjectType, TrackCategory


def test_reader_matches_av2_loader(tmp_path, write_scenario):
    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
    from av2.map.map_api import ArgoverseStaticMap

    d = write_scenario(tmp_path / "train", "s1", np.random.default_rng(3))
    ours = read_scenario(d / "scenario_s1.parquet")
    ref = load_argoverse_scenario_parquet(d / "scenario_s1.parquet")
    assert [t.track_id for t in ours.tracks] == [t.track_id for t in ref.tracks]
    assert ours.focal_track_id == ref.focal_track_id and ours.city_name == ref.city_name
    assert ours.num_timestamps == len(ref.timestamps_ns) == 110
    for a, b in zip(ours.tracks, ref.tracks):
        assert a.object_type.value == b.object_type.value and int(a.category) == int(b.category.value)
        np.testing.assert_array_equal(a.timesteps, [s.timestep for s in b.object_states])
        np.testing.assert_allclose(a.position, [s.position for s in b.object_states])
        np.testing.assert_allclose(a.heading, [s.heading for s in b.object_states])
        np.testing.assert_allclose(a.velocity, [s.velocity for s in b.object_states])

    m = read_map(d / "log_map_archive_s1.json")
    ref_map = ArgoverseStaticMap.from_json(d / "log_map_archive_s1.json")
    assert list(m.lane_segments) == list(ref_map.vector_lane_segments)
    for lid, lane in m.lane_segments.items():
        r = ref_map.vector_lane_segments[lid]
        np.testing.assert_allclose(lane.left_boundary, r.left_lane_boundary.xyz)
        np.testing.assert_allclose(lane.right_boundary, r.right_lane_boundary.xyz)
        assert lane.successors == r.successors and lane.right_neighbor_id == r.right_neighbor_id
        assert lane.left_mark_type.value == r.left_mark_type.value
    # lane 103 has no centerline key: ours is the boundaries' midline, as av2's (10 points)
    np.testing.assert_allclose(m.lane_segments[103].centerline, ref_map.get_lane_segment_centerline(103))
    cw = m.pedestrian_crossings[9]
    np.testing.assert_allclose(cw.edge1, ref_map.vector_pedestrian_crossings[9].edge1.xyz)


def test_track_contents(tmp_path, write_scenario):
    d = write_scenario(tmp_path / "train", "s2", np.random.default_rng(0))
    sc = read_scenario(d / "scenario_s2.parquet")
    by_id = {t.track_id: t for t in sc.tracks}
    assert by_id["3"].object_type is ObjectType.PEDESTRIAN
    assert by_id["1"].category is TrackCategory.FOCAL_TRACK
    np.testing.assert_array_equal(by_id["3"].timesteps, np.arange(10, 80))
    assert sc.focal_track.track_id == "1"


def test_list_scenarios_and_bad_folders(tmp_path, write_dataset):
    write_dataset(tmp_path / "ds", {"train": 3})
    files = list_scenarios(tmp_path / "ds", "train")
    assert [f.scenario_id for f in files] == ["train0000", "train0001", "train0002"]
    with pytest.raises(PctpError, match="no such split"):
        list_scenarios(tmp_path / "ds", "val")
    (tmp_path / "empty" / "train").mkdir(parents=True)
    with pytest.raises(PctpError, match="no scenarios"):
        list_scenarios(tmp_path / "empty", "train")
    (files[0].map_json).unlink()
    with pytest.raises(PctpError, match="map file missing"):
        list_scenarios(tmp_path / "ds", "train")


def test_bad_columns(tmp_path, scenario_table):
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = scenario_table("x", np.random.default_rng(0))
    pq.write_table(table.drop_columns(["heading"]), tmp_path / "a.parquet")
    with pytest.raises(PctpError, match=r"a.parquet: missing AV2 column.*heading"):
        read_scenario(tmp_path / "a.parquet")
    i = table.schema.get_field_index("object_type")
    upper = table.set_column(i, "object_type", pa.array(["VEHICLE"] * table.num_rows))
    pq.write_table(upper, tmp_path / "b.parquet")
    with pytest.raises(PctpError, match="b.parquet: track '1' has object_type 'VEHICLE' / category 3"):
        read_scenario(tmp_path / "b.parquet")


def test_corrupt_files_name_the_file(tmp_path, write_scenario):
    d = write_scenario(tmp_path / "train", "s3", np.random.default_rng(0))
    pq_path, map_path = d / "scenario_s3.parquet", d / "log_map_archive_s3.json"
    pq_path.write_bytes(pq_path.read_bytes()[:200])
    with pytest.raises(PctpError, match="scenario_s3.parquet"):
        read_scenario(pq_path)
    map_path.write_text('{"lane_segments": {')
    with pytest.raises(PctpError, match="log_map_archive_s3.json.*not valid JSON"):
        read_map(map_path)
    map_path.write_text('{"lane_segments": {}}')
    with pytest.raises(PctpError, match="not an AV2 map"):
        read_map(map_path)


def test_fixture_loads_with_real_av2(tmp_path, write_scenario):
    from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
    from av2.map.map_api import ArgoverseStaticMap

    d = write_scenario(tmp_path / "val", "abc123", np.random.default_rng(1))
    sc = load_argoverse_scenario_parquet(d / "scenario_abc123.parquet")
    assert sc.focal_track_id == "1" and len(sc.tracks) == 7
    m = ArgoverseStaticMap.from_json(d / "log_map_archive_abc123.json")
    assert set(m.vector_lane_segments) == {101, 102, 103}
    assert len(m.vector_pedestrian_crossings) == 1
