"""Features of the hand-made scenario: which agents, masks, agent-frame targets, map polygons/points/edges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from pctp_sumo.data.batch import (
    EDGE_LEFT,
    EDGE_PRED,
    EDGE_RIGHT,
    EDGE_SUCC,
    POINT_TYPE_CENTERLINE,
    POINT_TYPE_CROSSWALK,
    Batch,
)
from pctp_sumo.data.features import build_features, to_agent_frame, to_map_frame
from pctp_sumo.data.reader import read_map, read_scenario
from pctp_sumo.errors import PctpError


@pytest.fixture()
def scene_and_scenario(tmp_path, write_scenario):
    d = write_scenario(tmp_path / "train", "f1", np.random.default_rng(5))
    sc = read_scenario(d / "scenario_f1.parquet")
    return build_features(sc, read_map(d / "log_map_archive_f1.json")), sc


def test_agents_and_masks(scene_and_scenario):
    f, sc = scene_and_scenario
    # "5" appears only in the future: not an agent. "6" is an agent but not valid at t=49.
    assert f.track_ids == ["1", "2", "3", "4", "6", "AV"]
    assert f.track_ids[f.focal_index] == "1"
    N = 6
    assert f.agent_position.shape == (N, 50, 2) and f.agent_valid.shape == (N, 50)
    assert f.target.shape == (N, 60, 2) and f.target_valid.shape == (N, 60)
    i3, i4, i6 = f.track_ids.index("3"), f.track_ids.index("4"), f.track_ids.index("6")
    np.testing.assert_array_equal(f.agent_valid[i3], np.arange(50) >= 10)
    # pedestrian valid at t=49 and until step 79 -> future steps 50..79 valid
    np.testing.assert_array_equal(f.target_valid[i3], np.arange(60) < 30)
    # static gone before t=49, cyclist back in the future but not at t=49: predict mask all False
    assert not f.target_valid[i4].any() and not f.target_valid[i6].any()
    assert (f.target[i6] == 0).all() and (f.origin[i6] == 0).all()
    assert f.target_valid[f.focal_index].all()
    assert f.agent_category[f.focal_index] == 3 and f.agent_type[i3] == 1  # pedestrian index


def test_target_is_future_in_agent_frame(scene_and_scenario):
    f, sc = scene_and_scenario
    focal = sc.focal_track
    np.testing.assert_allclose(f.origin[f.focal_index], focal.position[49], atol=1e-4)
    np.testing.assert_allclose(f.theta[f.focal_index], focal.heading[49], atol=1e-6)
    back = to_map_frame(
        f.target[f.focal_index][None], f.origin[f.focal_index][None], f.theta[f.focal_index][None]
    )
    np.testing.assert_allclose(back[0], focal.position[50:], atol=1e-3)
    # the agent frame's x axis is the heading: a straight constant-speed car moves along +x only
    i2 = f.track_ids.index("2")
    assert np.abs(f.target[i2, :, 1]).max() < 1e-4 and (np.diff(f.target[i2, :, 0]) > 0).all()
    # torch path of the same helpers, and the round trip
    t = torch.from_numpy(f.target)
    rt = to_agent_frame(
        to_map_frame(t, torch.from_numpy(f.origin), torch.from_numpy(f.theta)),
        torch.from_numpy(f.origin),
        torch.from_numpy(f.theta),
    )
    torch.testing.assert_close(rt, t, atol=1e-3, rtol=0)


def test_map_polygons_points_edges(scene_and_scenario):
    f, _ = scene_and_scenario
    # 3 lanes + 2 polygons for the one crosswalk
    assert len(f.polygon_type) == 5
    np.testing.assert_array_equal(f.polygon_type, [0, 2, 0, 3, 3])
    np.testing.assert_array_equal(f.polygon_is_intersection, [0, 0, 1, 2, 2])
    np.testing.assert_allclose(f.polygon_position[0], [-50, 0], atol=1e-5)
    np.testing.assert_allclose(f.polygon_orientation[:3], 0, atol=1e-6)
    # crosswalk from y=-5.25 to 1.75 along x=61.5, then the reverse direction
    np.testing.assert_allclose(f.polygon_position[3], [61.5, -5.25], atol=1e-5)
    np.testing.assert_allclose(f.polygon_orientation[3:], [np.pi / 2, -np.pi / 2], atol=1e-6)
    # lane points: 4 + 4 boundary segments, 9 centerline segments (lanes 101, 102) / 9 (lane 103, midline)
    counts = np.bincount(f.point_polygon, minlength=5)
    # crosswalk: 1 + 1 edge segments, ceil(7/2)+1 = 5 midline points -> 4 segments
    np.testing.assert_array_equal(counts, [17, 17, 17, 6, 6])
    lane0 = f.point_polygon == 0
    np.testing.assert_array_equal(np.bincount(f.point_side[lane0]), [4, 4, 9])
    assert (f.point_type[lane0 & (f.point_side == 2)] == POINT_TYPE_CENTERLINE).all()
    assert (f.point_type[lane0 & (f.point_side == 0)] == 4).all()  # DOUBLE_SOLID_YELLOW
    np.testing.assert_allclose(f.point_magnitude[lane0 & (f.point_side == 0)], 50.0, atol=1e-4)
    cw = f.point_polygon == 3
    assert (f.point_type[cw & (f.point_side < 2)] == POINT_TYPE_CROSSWALK).all()
    np.testing.assert_allclose(f.point_orientation[cw], np.pi / 2, atol=1e-6)
    np.testing.assert_allclose(f.point_orientation[f.point_polygon == 4], -np.pi / 2, atol=1e-6)
    # the crossing goes +y, so the left edge is the one at smaller x (edge1, x=60)
    np.testing.assert_allclose(f.point_position[cw & (f.point_side == 0)][:, 0], 60.0)
    edges = {(int(s), int(d), int(k)) for s, d, k in zip(*f.polygon_edge_index, f.polygon_edge_type)}
    # 101 -> right 102, succ 103; 102 -> left 101, succ 999 (outside: dropped); 103 -> pred 101
    assert edges == {(1, 0, EDGE_RIGHT), (2, 0, EDGE_SUCC), (0, 1, EDGE_LEFT), (0, 2, EDGE_PRED)}


def test_collate_cuts_horizon_and_offsets(tmp_path, write_scenario):
    scenes = []
    for i in range(2):
        d = write_scenario(tmp_path / "train", f"c{i}", np.random.default_rng(i))
        scenes.append(
            build_features(
                read_scenario(d / f"scenario_c{i}.parquet"), read_map(d / f"log_map_archive_c{i}.json")
            )
        )
    b = Batch.collate(scenes, horizon=30)
    assert b.target.shape == (12, 30, 2) and b.horizon == 30
    torch.testing.assert_close(b.target[6:], torch.from_numpy(scenes[1].target[:, :30]))
    assert b.focal_index.tolist() == [0, 6]
    assert b.polygon_edge_index.max() == 7 and b.point_polygon.max() == 9  # lanes 5..7 of scene 1


def test_focal_not_observed_is_an_error(tmp_path, write_scenario):
    d = write_scenario(tmp_path / "train", "f2", np.random.default_rng(0))
    sc = read_scenario(d / "scenario_f2.parquet")
    sc = dataclasses.replace(sc, focal_track_id="5")  # "5" appears only in the future
    with pytest.raises(PctpError, match="focal track '5'"):
        build_features(sc, read_map(d / "log_map_archive_f2.json"))
