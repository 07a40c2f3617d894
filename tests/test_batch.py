"""Batch.collate: offsets of map indices and focal agents, horizon cut, scene-index vectors."""

from __future__ import annotations

import numpy as np
import pytest

from pctp_sumo.data.batch import Batch, SceneFeatures


def scene(sid: str, n: int, m: int, future: int = 8, history: int = 5) -> SceneFeatures:
    rng = np.random.default_rng(n * 10 + m)
    p = 2 * m
    return SceneFeatures(
        scenario_id=sid,
        track_ids=[str(i) for i in range(n)],
        focal_index=n - 1,
        agent_position=rng.normal(size=(n, history, 2)).astype(np.float32),
        agent_heading=rng.normal(size=(n, history)).astype(np.float32),
        agent_velocity=rng.normal(size=(n, history, 2)).astype(np.float32),
        agent_valid=np.ones((n, history), bool),
        agent_type=np.zeros(n, np.int64),
        agent_category=np.ones(n, np.int64),
        origin=np.zeros((n, 2), np.float32),
        theta=np.zeros(n, np.float32),
        target=np.arange(n * future * 2, dtype=np.float32).reshape(n, future, 2),
        target_valid=np.ones((n, future), bool),
        polygon_position=rng.normal(size=(m, 2)).astype(np.float32),
        polygon_orientation=np.zeros(m, np.float32),
        polygon_type=np.zeros(m, np.int64),
        polygon_is_intersection=np.zeros(m, np.int64),
        point_position=rng.normal(size=(p, 2)).astype(np.float32),
        point_orientation=np.zeros(p, np.float32),
        point_magnitude=np.ones(p, np.float32),
        point_type=np.zeros(p, np.int64),
        point_side=np.zeros(p, np.int64),
        point_polygon=np.repeat(np.arange(m), 2),
        polygon_edge_index=np.array([[0], [m - 1]], np.int64),
        polygon_edge_type=np.array([2], np.int64),
    )


def test_collate_offsets_and_horizon():
    a, b = scene("a", n=3, m=4), scene("b", n=2, m=5)
    batch = Batch.collate([a, b], horizon=6)
    assert batch.scenario_ids == ["a", "b"]
    assert batch.agent_batch.tolist() == [0, 0, 0, 1, 1]
    assert batch.polygon_batch.tolist() == [0] * 4 + [1] * 5
    assert batch.focal_index.tolist() == [2, 4]
    assert batch.point_polygon.tolist() == [0, 0, 1, 1, 2, 2, 3, 3] + [4, 4, 5, 5, 6, 6, 7, 7, 8, 8]
    assert batch.polygon_edge_index.tolist() == [[0, 4], [3, 8]]
    assert batch.target.shape == (5, 6, 2) and batch.horizon == 6 and batch.num_history == 5
    np.testing.assert_array_equal(batch.target[3].numpy(), b.target[0, :6])


def test_collate_refuses_horizon_beyond_recording():
    with pytest.raises(ValueError, match="exceeds the recorded future"):
        Batch.collate([scene("a", 2, 2, future=8)], horizon=9)


def test_field_groups_cover_every_array_of_scene_features() -> None:
    from dataclasses import fields

    from pctp_sumo.data.batch import FIELD_GROUPS, SceneFeatures

    grouped = [n for names in FIELD_GROUPS.values() for n in names]
    arrays = [
        f.name for f in fields(SceneFeatures) if f.name not in ("scenario_id", "track_ids", "focal_index")
    ]
    assert sorted(grouped) == sorted(arrays) and len(grouped) == len(set(grouped))
