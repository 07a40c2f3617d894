"""SUMO → AV2 conventions: compass degrees, front bumper → box centre along the driven path, turn-rate
limits, track splits at jumps, velocity vectors."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from pctp_sumo.sim.demand import DemandRecipe, write_demand
from pctp_sumo.sim.frames import (
    limit_turn_rate,
    path_boxes,
    split_jumps,
    sumo_angle_to_heading,
    sumo_to_av2,
    wrap_angle,
)
from pctp_sumo.sim.networks import build_network, resolve_network
from pctp_sumo.sim.runner import simulate


@pytest.mark.parametrize(
    ("angle", "heading"),
    [
        (0.0, np.pi / 2),
        (90.0, 0.0),
        (180.0, -np.pi / 2),
        (270.0, -np.pi),
        (45.0, np.pi / 4),
        (359.0, np.radians(91)),
    ],
)
def test_compass_to_heading(angle: float, heading: float) -> None:
    h = sumo_angle_to_heading(np.array([angle]))[0]
    assert -np.pi <= h < np.pi
    assert np.isclose(wrap_angle(np.array([h - heading]))[0], 0.0, atol=1e-12)


def test_front_bumper_to_centre_and_velocity() -> None:
    # heading east (90°): the centre is half a length west of the front bumper; moving north (0°): south
    c, h, v = sumo_to_av2(np.array([[10.0, 5.0], [0.0, 0.0]]), np.array([90.0, 0.0]), np.array([2.0, 3.0]),
                          np.array([4.0, 12.0]))  # fmt: skip
    np.testing.assert_allclose(c, [[8.0, 5.0], [0.0, -6.0]], atol=1e-12)
    np.testing.assert_allclose(h, [0.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(v, [[2.0, 0.0], [0.0, 3.0]], atol=1e-12)


def test_recorded_motion_agrees_with_heading_and_velocity(tmp_path: Path, monkeypatch) -> None:
    """In a real run, centre displacements match velocity·dt and point along the heading."""
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    net = build_network(resolve_network("roundabout"))
    with tempfile.TemporaryDirectory() as d:
        routes = write_demand(net, DemandRecipe(pedestrian=0.0, bicycle=0.0), 3, 60, Path(d))
        rec = simulate(net, routes, seed=3, warmup_s=20.0, record_s=20.0)
    assert rec is not None and len(rec.step) > 1000
    order = np.lexsort((rec.step, rec.obj))
    obj, step = rec.obj[order], rec.step[order]
    nxt = (obj[1:] == obj[:-1]) & (step[1:] == step[:-1] + 1)
    i = np.flatnonzero(nxt)
    disp = rec.position[order][i + 1] - rec.position[order][i]
    spd = rec.speed[order][i + 1]
    # straight, steady, moving states: heading barely changes between steps
    dh = np.abs(wrap_angle(rec.heading[order][i + 1] - rec.heading[order][i]))
    ok = (spd > 3.0) & (dh < 1e-3) & (np.abs(rec.speed[order][i] - spd) < 0.05)
    assert ok.sum() > 200
    # SUMO moves with the speed of the new step (Euler update). A few states sit on lanes whose
    # nominal length differs from their drawn shape (junction corners), where SUMO scales the motion.
    vel = rec.velocity[order][i + 1][ok]
    err = np.linalg.norm(disp[ok] - vel * 0.1, axis=1)
    assert np.mean(err < 0.02) > 0.99 and err.max() < 0.15
    ang = np.arctan2(disp[ok][:, 1], disp[ok][:, 0])
    off = np.abs(wrap_angle(ang - rec.heading[order][i + 1][ok]))
    assert np.mean(off < 1e-3) > 0.97 and off.max() < 0.2  # lane changes add a little sideways motion


def test_sumo_positions_are_lane_positions_for_vehicles_and_persons(tmp_path: Path, monkeypatch) -> None:
    """getPosition is the point at getLanePosition along the lane for vehicles *and* pedestrians, and
    SUMO's lane position is an object's front (vehicles: front bumper; striping pedestrians: their
    front in walking direction, ``getMaxX``), so one front → centre shift serves both."""
    import sumolib

    from pctp_sumo.sim.runner import _sumo_args
    from pctp_sumo.sim.toolchain import import_libsumo

    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    net = build_network(resolve_network("urban"))
    recipe = DemandRecipe(passenger=0.5, bus=0, truck=0, motorcycle=0, bicycle=0, pedestrian=1.0)
    routes = write_demand(net, recipe, 4, 60, tmp_path)
    lanes = sumolib.net.readNet(str(net))
    libsumo = import_libsumo()
    libsumo.start(_sumo_args(net, routes, 4, 60, tmp_path))
    gaps = {"vehicle": [], "person": []}
    try:
        for _ in range(400):
            libsumo.simulationStep()
            for kind in gaps:
                dom = getattr(libsumo, kind)
                for i in dom.getIDList():
                    lane = dom.getLaneID(i)
                    if not lane or lane.startswith(":"):
                        continue
                    along = sumolib.geomhelper.polygonOffsetWithMinimumDistanceToPoint(
                        dom.getPosition(i), lanes.getLane(lane).getShape()
                    )
                    gaps[kind].append(along - dom.getLanePosition(i))
    finally:
        libsumo.close()
    for kind, g in gaps.items():
        assert len(g) > 100, kind
        assert np.median(np.abs(g)) < 0.05, kind


def test_straight_path_box_is_half_a_length_behind_the_front() -> None:
    n = 30
    front = np.stack([np.arange(n) * 1.0, np.full(n, 2.0)], axis=1)
    obj = np.zeros(n, dtype=np.int64)
    centre, heading = path_boxes(obj, front, np.zeros(n), np.full(n, 12.0))
    np.testing.assert_allclose(centre, front - [6.0, 0.0], atol=1e-9)  # also before 12 m of travel
    np.testing.assert_allclose(heading, 0.0, atol=1e-12)


def test_path_box_on_a_circle_is_the_chord_of_the_driven_arc() -> None:
    """A bus (12 m) driving a circle of radius 20 m: its back is 12 m of arc behind its front."""
    r, length = 20.0, 12.0
    a = np.linspace(0, 3.0, 301)  # 60 m of arc, 0.2 m a step
    front = r * np.stack([np.cos(a), np.sin(a)], axis=1)
    obj = np.zeros(len(a), dtype=np.int64)
    centre, heading = path_boxes(obj, front, np.full(len(a), np.pi / 2), np.full(len(a), length))
    late = a >= length / r + 0.01
    back_a = a[late] - length / r
    back = r * np.stack([np.cos(back_a), np.sin(back_a)], axis=1)
    # the polyline's chords are a hair shorter than the arc: 1e-3 m over 12 m
    np.testing.assert_allclose(centre[late], (front[late] + back) / 2, atol=2e-3)
    chord = front[late] - back
    np.testing.assert_allclose(heading[late], np.arctan2(chord[:, 1], chord[:, 0]), atol=2e-4)
    assert np.abs(wrap_angle(np.diff(heading))).max() < 0.05  # no swing anywhere, start included


def test_path_boxes_keep_objects_apart() -> None:
    front = np.array([[0.0, 0.0], [1.0, 0.0], [100.0, 50.0], [100.0, 51.0]])
    obj = np.array([0, 0, 1, 1])
    centre, heading = path_boxes(obj, front, np.array([0.0, 0.0, np.pi / 2, np.pi / 2]), np.full(4, 4.0))
    np.testing.assert_allclose(centre, [[-2, 0], [-1, 0], [100, 48], [100, 49]], atol=1e-9)
    np.testing.assert_allclose(heading, [0, 0, np.pi / 2, np.pi / 2], atol=1e-12)


def test_turn_rate_limit_turns_a_snap_at_the_limit_then_follows() -> None:
    raw = np.r_[np.zeros(5), np.full(10, np.pi / 2)]  # a pedestrian's angle snapping 90° at a corner
    obj = np.zeros(len(raw), dtype=np.int64)
    out = limit_turn_rate(obj, raw, max_turn=0.3)
    np.testing.assert_allclose(out[:5], 0.0)
    np.testing.assert_allclose(out[5:10], 0.3 * np.arange(1, 6))
    np.testing.assert_allclose(out[10:], np.pi / 2)
    assert np.abs(np.diff(out)).max() <= 0.3 + 1e-12


def test_turn_rate_limit_wraps_and_never_carries_into_the_next_object() -> None:
    raw = np.array([3.0, -3.0, -3.0, 1.0, 1.0])  # 3.0 → -3.0 is a 0.28 rad turn across ±π
    obj = np.array([0, 0, 0, 1, 1])
    np.testing.assert_allclose(limit_turn_rate(obj, raw, 0.3), raw)


def test_a_jump_splits_the_track() -> None:
    obj = np.zeros(6, dtype=np.int64)
    step = np.arange(6)
    front = np.array([[0, 0], [1, 0], [2, 0], [14, 0], [15, 0], [16, 0]], dtype=np.float64)
    speed = np.full(6, 10.0)  # 1 m per step allowed, + 0.5 m slack
    assert split_jumps(obj, step, front, speed).tolist() == [False, False, False, True, False, False]
    gap = np.array([0, 1, 2, 5, 6, 7])
    assert split_jumps(obj, gap, front, speed).tolist()[3]


def test_recorded_runs_have_no_impossible_steps(tmp_path: Path, monkeypatch) -> None:
    """Buses, trucks, cars and pedestrians on the signalised grid and the urban net (walking areas):
    every recorded track passes the datasheet's impossible-step test."""
    from pctp_sumo.scenarios.types import ObjectType, Track, TrackCategory
    from pctp_sumo.stats.datasheet import impossible_steps

    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    for name in ("grid", "urban"):
        net = build_network(resolve_network(name))
        demand = DemandRecipe(bus=0.3, truck=0.2, pedestrian=0.5)
        with tempfile.TemporaryDirectory() as d:
            routes = write_demand(net, demand, 5, 60, Path(d))
            rec = simulate(net, routes, seed=5, warmup_s=20.0, record_s=30.0)
        assert rec is not None
        types = {t for t in rec.object_types}
        assert ObjectType.BUS in types and ObjectType.PEDESTRIAN in types
        bounds = np.flatnonzero(np.r_[True, rec.obj[1:] != rec.obj[:-1], True])
        for a, b in zip(bounds[:-1], bounds[1:]):
            tr = Track("x", ObjectType.VEHICLE, TrackCategory.UNSCORED_TRACK, rec.step[a:b],
                       rec.position[a:b], rec.heading[a:b], rec.velocity[a:b])  # fmt: skip
            assert impossible_steps(tr) == (0, 0), (name, rec.object_ids[rec.obj[a]])
