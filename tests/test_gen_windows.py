"""Cutting a recorded run into scenarios, on a hand-made run: ranges, focal choice, horizons, noise."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pctp_sumo.scenarios.record import RunRecord
from pctp_sumo.scenarios.types import ObjectType, TrackCategory
from pctp_sumo.scenarios.windows import WindowRecipe, count_scenarios, cut_scenarios

STEPS = 400


def synthetic_run() -> RunRecord:
    """Object 0: a car at 10 m/s along +x from 0 (the only AV candidate).
    Object 1: a car 20 m ahead at the same speed (always in range; the only focal candidate).
    Object 2: a pedestrian standing 150 m to the side (never in range).
    Object 3: a truck starting 90 m behind and falling back at 5 m/s (leaves the 100 m range).
    """
    t = np.arange(STEPS)
    tracks = {
        0: np.stack([t * 1.0, np.zeros(STEPS)], 1),
        1: np.stack([20 + t * 1.0, np.zeros(STEPS)], 1),
        2: np.stack([np.full(STEPS, 50.0), np.full(STEPS, 150.0)], 1),
        3: np.stack([-90 + t * 0.5, np.full(STEPS, 3.5)], 1),
    }
    step = np.concatenate([t for _ in tracks])
    obj = np.concatenate([np.full(STEPS, o) for o in tracks])
    pos = np.concatenate(list(tracks.values()))
    order = np.lexsort((obj, step))  # the runner records in step order
    n = len(step)
    return RunRecord(
        step=step[order], obj=obj[order], position=pos[order], heading=np.zeros(n),
        velocity=np.tile([10.0, 0.0], (n, 1)), speed=np.full(n, 10.0),
        object_ids=["a", "b", "c", "d"],
        object_types=[ObjectType.VEHICLE, ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.VEHICLE],
        object_vclass=["passenger", "taxi", "pedestrian", "truck"], num_steps=STEPS,
        first_step_ns=123 * 100_000_000, lc_obj=np.array([1]), lc_step=np.array([75]), lc_dir=np.array([1]),
    )  # fmt: skip


def test_windows_focal_av_range_and_categories() -> None:
    rec = synthetic_run()
    recipe = WindowRecipe(stride=50, focal_per_window=3)
    out = list(cut_scenarios(rec, recipe, "p", "city", seed=1, quota=100))
    assert len(out) == count_scenarios(rec, recipe, seed=1) == len(range(0, STEPS - 110 + 1, 50))
    for scenario, points, info in out:
        assert scenario.focal_track_id == "1" and info.focal_track_id == "1"
        tracks = {t.track_id: t for t in scenario.tracks}
        assert set(tracks) <= {"AV", "1", "3"}  # the pedestrian is never within 100 m
        assert tracks["AV"].category == TrackCategory.UNSCORED_TRACK and len(tracks["AV"].timesteps) == 110
        assert tracks["1"].category == TrackCategory.FOCAL_TRACK
        np.testing.assert_array_equal(tracks["1"].timesteps, np.arange(110))
        av_x = tracks["AV"].position[:, 0]
        if "3" in tracks:
            t3 = tracks["3"]
            assert np.all(np.abs(t3.position[:, 0] - av_x[t3.timesteps]) <= 100.0)
            assert t3.category != TrackCategory.SCORED_TRACK  # it drops out of range
        assert scenario.start_timestamp_ns == 123 * 100_000_000 + info.window_start * 100_000_000
        np.testing.assert_array_equal(points, tracks["AV"].position)  # AV2 crops the map around the ego
    first = out[0][2]
    assert first.window_start == 0 and first.focal_behaviour.value == "lane_change_left"  # step 75: future
    assert out[1][2].focal_behaviour.value == "straight"  # the change at step 75 is in its history


def test_quota_ids_and_long_horizons() -> None:
    rec = synthetic_run()
    long = WindowRecipe(history=50, future=120, stride=10)
    out = list(cut_scenarios(rec, long, "p", "city", seed=1, quota=5))
    assert len(out) == 5
    assert all(s.num_timestamps == 170 and s.num_observed == 50 for s, _, _ in out)
    ids = [s.scenario_id for s, _, _ in out]
    assert len(set(ids)) == 5 and not any("_" in i for i in ids)
    again = [s.scenario_id for s, _, _ in cut_scenarios(rec, long, "p", "city", seed=1, quota=5)]
    other = [s.scenario_id for s, _, _ in cut_scenarios(rec, long, "q", "city", seed=1, quota=5)]
    assert again == ids and not set(other) & set(ids)


def test_position_noise_is_seeded_and_spares_nothing_else() -> None:
    rec = synthetic_run()
    clean = list(cut_scenarios(rec, WindowRecipe(stride=100), "p", "c", seed=1, quota=2))
    noisy = WindowRecipe(stride=100, position_noise=0.3)
    a = list(cut_scenarios(rec, noisy, "p", "c", seed=1, quota=2))
    b = list(cut_scenarios(rec, noisy, "p", "c", seed=1, quota=2))
    for (sc, _, _), (sn, _, _), (sb, _, _) in zip(clean, a, b):
        for tc, tn, tb in zip(sc.tracks, sn.tracks, sb.tracks):
            d = tn.position - tc.position
            assert 0.1 < d.std() < 0.5 and abs(d.mean()) < 0.2
            np.testing.assert_array_equal(tn.position, tb.position)
            np.testing.assert_array_equal(tn.timesteps, tc.timesteps)


def test_longer_record_keeps_earlier_windows() -> None:
    rec = synthetic_run()
    recipe = WindowRecipe(stride=20)
    keep = rec.step < 250
    short = replace(
        rec, step=rec.step[keep], obj=rec.obj[keep], position=rec.position[keep], heading=rec.heading[keep],
        velocity=rec.velocity[keep], speed=rec.speed[keep], num_steps=250,
    )  # fmt: skip
    a = [s.scenario_id for s, _, _ in cut_scenarios(short, recipe, "p", "c", seed=3, quota=100)]
    b = [s.scenario_id for s, _, _ in cut_scenarios(rec, recipe, "p", "c", seed=3, quota=100)]
    assert a and b[: len(a)] == a
