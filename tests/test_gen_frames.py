"""SUMO → AV2 conventions: compass degrees, front bumper → box centre, velocity vectors."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from pctp_sumo.scenarios.frames import sumo_angle_to_heading, sumo_to_av2, wrap_angle
from pctp_sumo.sim.demand import DemandRecipe, write_demand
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

    from pctp_sumo.sim.runner import _sumo_args, import_libsumo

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
