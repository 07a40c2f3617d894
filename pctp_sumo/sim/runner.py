"""One SUMO simulation under libsumo, recorded into flat per-state arrays.

libsumo holds one simulation per process and is not thread-safe, so each worker process runs its
runs one after another. Every vehicle and person is read with plain per-object getters each 0.1 s step
after the warm-up (under libsumo these are faster than subscriptions); the static attributes (type,
class, length, width) are read once per object. A vehicle that teleports (SUMO's jam resolution)
gets a new track from then on, so no track jumps across the map.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.frames import sumo_to_av2
from pctp_sumo.scenarios.types import ObjectType

STEP_S = 0.1

_VCLASS_TYPES = {
    "bus": ObjectType.BUS,
    "coach": ObjectType.BUS,
    "motorcycle": ObjectType.MOTORCYCLIST,
    "moped": ObjectType.MOTORCYCLIST,
    "bicycle": ObjectType.CYCLIST,
    "pedestrian": ObjectType.PEDESTRIAN,
}


@dataclass
class RunRecord:
    """All states of one run after warm-up, in AV2 conventions, rows in step order.

    ``step`` counts 0.1 s steps from the end of the warm-up; ``obj`` indexes the object tables;
    ``lane`` indexes ``lane_ids`` (-1 for persons). Positions are box centres (metres, network frame),
    headings radians CCW from +x, velocities m/s vectors.
    """

    step: np.ndarray  # (N,) int64
    obj: np.ndarray  # (N,) int64
    position: np.ndarray  # (N, 2) float64
    heading: np.ndarray  # (N,) float64
    velocity: np.ndarray  # (N, 2) float64
    speed: np.ndarray  # (N,) float64
    lane: np.ndarray  # (N,) int64
    object_ids: list[str]  # SUMO id (+ "#k" after the k-th teleport)
    object_types: list[ObjectType]
    object_vclass: list[str]
    lane_ids: list[str]
    num_steps: int


def _sumo_args(net: Path, route_files: list[Path], seed: int, end_s: float, error_log: Path) -> list[str]:
    return ["sumo", "-n", str(net), "-r", ",".join(map(str, route_files)),
            "--step-length", f"{STEP_S}", "--seed", str(seed % 2**31),
            "--begin", "0", "--end", f"{end_s:.1f}",
            "--no-step-log", "--no-warnings", "--duration-log.disable", "--error-log", str(error_log),
            "--ignore-route-errors", "--time-to-teleport", "120", "--collision.action", "warn",
            "--pedestrian.model", "striping", "--default.action-step-length", "0.1",
            # continuous lane changes (3 s) instead of a 3 m sideways jump in one step
            "--lanechange.duration", "3"]  # fmt: skip


@contextlib.contextmanager
def _quiet_fds():
    """Silence SUMO's own stdout/stderr writes (C++ level), keeping Python's streams usable."""
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def simulate(
    net: Path, route_files: list[Path], seed: int, warmup_s: float, record_s: float, plain: bool = False
) -> RunRecord | None:
    """Run SUMO for ``warmup_s + record_s`` seconds and record every object after the warm-up.

    With ``plain=True`` nothing is queried or recorded (the baseline for "SUMO's own time") and
    ``None`` is returned. SUMO failing to start raises PctpError quoting SUMO's error text.
    """
    import libsumo

    warm_steps = int(round(warmup_s / STEP_S))
    rec_steps = int(round(record_s / STEP_S))
    with tempfile.TemporaryDirectory(prefix="pctp-sumo-") as tmp:
        error_log = Path(tmp) / "errors.log"
        try:
            with _quiet_fds():
                libsumo.start(_sumo_args(net, route_files, seed, warmup_s + record_s + 1, error_log))
        except Exception as e:
            text = error_log.read_text().strip() if error_log.is_file() else ""
            why = next((ln for ln in text.splitlines() if "rror" in ln), text or str(e))
            raise PctpError(f"{net}: SUMO failed to start: {why.strip()}") from None
        try:
            with _quiet_fds():
                return _loop(libsumo, warm_steps, rec_steps, plain)
        finally:
            with contextlib.suppress(Exception), _quiet_fds():
                libsumo.close()


def _loop(libsumo, warm_steps: int, rec_steps: int, plain: bool) -> RunRecord | None:  # noqa: ANN001
    sim, veh, per = libsumo.simulation, libsumo.vehicle, libsumo.person
    step_fn = libsumo.simulationStep
    for _ in range(warm_steps):
        step_fn()
    if plain:
        for _ in range(rec_steps):
            step_fn()
        return None
    v_pos, v_ang, v_spd, v_lane = veh.getPosition, veh.getAngle, veh.getSpeed, veh.getLaneID
    p_pos, p_ang, p_spd = per.getPosition, per.getAngle, per.getSpeed
    index: dict[str, int] = {}
    lane_index: dict[str, int] = {}
    ids: list[str] = []
    types: list[ObjectType] = []
    vclasses: list[str] = []
    lengths: list[float] = []
    teleports: dict[str, int] = {}
    rows: list[tuple] = []
    append = rows.append
    for s in range(rec_steps):
        step_fn()
        for vid in sim.getStartingTeleportIDList():
            teleports[vid] = teleports.get(vid, 0) + 1
            index.pop(vid, None)
        for vid in veh.getIDList():
            o = index.get(vid)
            if o is None:
                o = index[vid] = len(ids)
                k = teleports.get(vid, 0)
                ids.append(f"{vid}#{k}" if k else vid)
                vc = veh.getVehicleClass(vid)
                vclasses.append(vc)
                types.append(_VCLASS_TYPES.get(vc, ObjectType.VEHICLE))
                lengths.append(veh.getLength(vid))
            lane = v_lane(vid)
            li = lane_index.get(lane)
            if li is None:
                li = lane_index[lane] = len(lane_index)
            x, y = v_pos(vid)
            append((s, o, x, y, v_ang(vid), v_spd(vid), li))
        for pid in per.getIDList():
            key = "p:" + pid
            o = index.get(key)
            if o is None:
                o = index[key] = len(ids)
                ids.append(pid)
                vclasses.append("pedestrian")
                types.append(ObjectType.PEDESTRIAN)
                lengths.append(per.getLength(pid))
            x, y = p_pos(pid)
            append((s, o, x, y, p_ang(pid), p_spd(pid), -1))
    if not rows:
        return RunRecord(
            np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)),
            np.zeros(0), np.zeros(0, np.int64), ids, types, vclasses, list(lane_index), rec_steps,
        )  # fmt: skip
    arr = np.array(rows, dtype=np.float64)
    obj = arr[:, 1].astype(np.int64)
    centre, heading, velocity = sumo_to_av2(arr[:, 2:4], arr[:, 4], arr[:, 5], np.asarray(lengths)[obj])
    return RunRecord(
        step=arr[:, 0].astype(np.int64),
        obj=obj,
        position=centre,
        heading=heading,
        velocity=velocity,
        speed=arr[:, 5].copy(),
        lane=arr[:, 6].astype(np.int64),
        object_ids=ids,
        object_types=types,
        object_vclass=vclasses,
        lane_ids=list(lane_index),
        num_steps=rec_steps,
    )
