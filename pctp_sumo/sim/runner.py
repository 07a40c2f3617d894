"""One SUMO simulation under libsumo, recorded into flat per-state arrays.

libsumo holds one simulation per process and is not thread-safe, so each worker process runs its
runs one after another. Every vehicle and person is read with plain per-object getters each 0.1 s step
after the warm-up (under libsumo these are faster than subscriptions); the static attributes (type,
class, length, width) are read once per object. A vehicle that teleports (SUMO's jam resolution)
gets a new track from then on, and so does one whose front jumps further in a step than its speed
allows (``sim.frames``), so no track jumps across the map.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pctp_sumo.constants import STEP_S
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.record import RunRecord
from pctp_sumo.scenarios.types import STEP_NS, ObjectType
from pctp_sumo.sim.demand import PARKED_PREFIX
from pctp_sumo.sim.frames import limit_turn_rate, path_boxes, split_jumps, sumo_angle_to_heading
from pctp_sumo.sim.toolchain import import_libsumo

_VCLASS_TYPES = {
    "bus": ObjectType.BUS,
    "coach": ObjectType.BUS,
    "motorcycle": ObjectType.MOTORCYCLIST,
    "moped": ObjectType.MOTORCYCLIST,
    "bicycle": ObjectType.CYCLIST,
    "pedestrian": ObjectType.PEDESTRIAN,
}


def _sumo_args(net: Path, route_files: list[Path], seed: int, end_s: float, tmp: Path) -> list[str]:
    # parking areas are infrastructure: SUMO reads them only from additional files
    areas = [str(p) for p in route_files if p.name.endswith(".areas.xml")]
    routes = [str(p) for p in route_files if not p.name.endswith(".areas.xml")]
    extra = ["--additional-files", ",".join(areas)] if areas else []
    return ["sumo", "-n", str(net), "-r", ",".join(routes), *extra,
            "--step-length", f"{STEP_S}", "--seed", str(seed % 2**31),
            "--begin", "0", "--end", f"{end_s:.1f}",
            "--no-step-log", "--no-warnings", "--duration-log.disable",
            "--error-log", str(tmp / "errors.log"),
            "--ignore-route-errors", "--time-to-teleport", "120", "--collision.action", "warn",
            "--pedestrian.model", "striping", "--default.action-step-length", "0.1",
            # continuous lane changes (3 s) instead of a 3 m sideways jump in one step
            "--lanechange.duration", "3", "--lanechange-output", str(tmp / "lanechanges.xml"),
            "--lanechange-output.started"]  # fmt: skip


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
    net: Path,
    route_files: list[Path],
    seed: int,
    warmup_s: float,
    record_s: float,
    plain: bool = False,
    more: Callable[[RunRecord], int] | None = None,
    max_record_s: float | None = None,
) -> RunRecord | None:
    """Run SUMO for ``warmup_s`` seconds, then record every object for ``record_s`` seconds.

    With ``more``, recording goes on for ``more(record so far)`` further steps while that is positive,
    up to ``max_record_s`` in all: a run continues its own simulation until it can yield its quota,
    instead of leaving a shortfall for another run. With ``plain=True`` nothing is
    queried or recorded (the baseline for "SUMO's own time") and ``None`` is returned. SUMO failing
    to start raises PctpError quoting SUMO's error text.
    """
    libsumo = import_libsumo()
    warm_steps = int(round(warmup_s / STEP_S))
    rec_steps = int(round(record_s / STEP_S))
    max_steps = max(rec_steps, int(round((max_record_s or record_s) / STEP_S)))
    with tempfile.TemporaryDirectory(prefix="pctp-sumo-") as tmp_name:
        tmp = Path(tmp_name)
        args = _sumo_args(net, route_files, seed, (warm_steps + max_steps) * STEP_S + 1, tmp)
        if plain:
            args = args[: args.index("--lanechange-output")]
        try:
            with _quiet_fds():
                libsumo.start(args)
        except Exception as e:
            log = tmp / "errors.log"
            text = log.read_text().strip() if log.is_file() else ""
            why = next((ln for ln in text.splitlines() if "rror" in ln), text or str(e))
            raise PctpError(f"{net}: SUMO failed to start: {why.strip()}") from None
        try:
            with _quiet_fds():
                for _ in range(warm_steps):
                    libsumo.simulationStep()
                if plain:
                    for _ in range(rec_steps):
                        libsumo.simulationStep()
                    return None
                recorder = _Recorder(libsumo, warm_steps)
                recorder.record(rec_steps)
                while more is not None and recorder.steps < max_steps:
                    n = more(recorder.snapshot())
                    if n <= 0:
                        break
                    recorder.record(min(n, max_steps - recorder.steps))
        finally:
            with contextlib.suppress(Exception), _quiet_fds():
                libsumo.close()
        rec = recorder.snapshot()
        _add_lane_changes(rec, tmp / "lanechanges.xml", warm_steps)
        return rec


def _add_lane_changes(rec: RunRecord, path: Path, warm_steps: int) -> None:
    """Attach SUMO's lane-change events to the recorded objects (by id and time)."""
    by_id: dict[str, list[int]] = {}
    for o, sid in enumerate(rec.object_ids):
        by_id.setdefault(sid.split("#")[0], []).append(o)
    first = np.full(len(rec.object_ids), np.iinfo(np.int64).max)
    np.minimum.at(first, rec.obj, rec.step)
    objs, steps, dirs = [], [], []
    if path.is_file() and path.stat().st_size:
        for _, el in ET.iterparse(path):
            if el.tag != "change":
                continue
            step = int(round(float(el.get("time", "0")) / STEP_S)) - warm_steps - 1
            cands = [o for o in by_id.get(el.get("id", ""), []) if first[o] <= step]
            if cands and 0 <= step < rec.num_steps:
                objs.append(max(cands, key=lambda o: first[o]))  # the piece driving then
                steps.append(step)
                dirs.append(1 if int(el.get("dir", "0")) > 0 else -1)
            el.clear()
    rec.lc_obj = np.array(objs, dtype=np.int64)
    rec.lc_step = np.array(steps, dtype=np.int64)
    rec.lc_dir = np.array(dirs, dtype=np.int64)


def _getters(libsumo) -> dict:  # noqa: ANN001
    """The per-state getters. libsumo's public ones are one-line Python wrappers around its C
    extension; calling the extension directly saves a Python frame per call (about a third of the
    cost of recording, measured), with the public API as the fallback should a release rename them."""
    names = ("vehicle_getPosition", "vehicle_getAngle", "vehicle_getSpeed",
             "person_getPosition", "person_getAngle", "person_getSpeed")  # fmt: skip
    ext = getattr(libsumo, "_libsumo", None)
    out = {}
    for name in names:
        domain, fn = name.split("_", 1)
        out[name] = getattr(ext, name, None) or getattr(getattr(libsumo, domain), fn)
    return out


class _Recorder:
    """Accumulates per-state columns step by step; ``snapshot`` turns them into a RunRecord.

    Each step reads a whole ID list through ``map`` over libsumo's C getters, so the per-state work
    runs without Python bytecode; only objects seen for the first time take the slow path.
    """

    def __init__(self, libsumo, warm_steps: int) -> None:  # noqa: ANN001
        self.libsumo = libsumo
        self.warm_steps = warm_steps
        self.steps = 0
        self.index: dict[str, int] = {}
        self.ids: list[str] = []
        self.types: list[ObjectType] = []
        self.vclasses: list[str] = []
        self.lengths: list[float] = []
        self.teleports: dict[str, int] = {}
        self.counts: list[int] = []  # states per recorded step
        self.obj: list[int] = []
        self.xy: list[tuple[float, float]] = []
        self.angle: list[float] = []
        self.speed: list[float] = []
        self._snapshot: RunRecord | None = None

    def _new_vehicle(self, vid: str) -> int:
        veh = self.libsumo.vehicle
        o = self.index[vid] = len(self.ids)
        k = self.teleports.get(vid, 0)
        self.ids.append(f"{vid}#{k}" if k else vid)
        if vid.startswith(PARKED_PREFIX):
            # parked for longer than the run: a static object, as AV2 labels parked cars
            self.vclasses.append("parked")
            self.types.append(ObjectType.STATIC)
        else:
            vc = veh.getVehicleClass(vid)
            self.vclasses.append(vc)
            self.types.append(_VCLASS_TYPES.get(vc, ObjectType.VEHICLE))
        self.lengths.append(veh.getLength(vid))
        return o

    def _new_person(self, key: str) -> int:
        o = self.index[key] = len(self.ids)
        pid = key[2:]
        self.ids.append(pid)
        self.vclasses.append("pedestrian")
        self.types.append(ObjectType.PEDESTRIAN)
        self.lengths.append(self.libsumo.person.getLength(pid))
        return o

    def record(self, n: int) -> None:
        libsumo = self.libsumo
        step_fn = libsumo.simulationStep
        g = _getters(libsumo)
        v_pos, v_ang, v_spd = g["vehicle_getPosition"], g["vehicle_getAngle"], g["vehicle_getSpeed"]
        p_pos, p_ang, p_spd = g["person_getPosition"], g["person_getAngle"], g["person_getSpeed"]
        v_ids, p_ids = libsumo.vehicle.getIDList, libsumo.person.getIDList
        teleporting = libsumo.simulation.getStartingTeleportIDList
        lookup = self.index.get
        obj, xy, angle, speed, counts = self.obj, self.xy, self.angle, self.speed, self.counts
        for _ in range(n):
            step_fn()
            for vid in teleporting():
                self.teleports[vid] = self.teleports.get(vid, 0) + 1
                self.index.pop(vid, None)
            vids = v_ids()
            os_ = list(map(lookup, vids))
            if None in os_:
                os_ = [self._new_vehicle(v) if o is None else o for v, o in zip(vids, os_)]
            pids = p_ids()
            if pids:
                keys = ["p:" + p for p in pids]
                ps = list(map(lookup, keys))
                if None in ps:
                    ps = [self._new_person(k) if o is None else o for k, o in zip(keys, ps)]
                os_ += ps
            obj += os_
            xy += map(v_pos, vids)
            angle += map(v_ang, vids)
            speed += map(v_spd, vids)
            if pids:
                xy += map(p_pos, pids)
                angle += map(p_ang, pids)
                speed += map(p_spd, pids)
            counts.append(len(os_))
        self.steps += n

    def snapshot(self) -> RunRecord:
        """The record so far (the same object until more steps are recorded), rows sorted by
        (object, step), with boxes, headings and track splits as ``sim.frames`` describes."""
        if self._snapshot is not None and self._snapshot.num_steps == self.steps:
            return self._snapshot
        step = np.repeat(np.arange(self.steps, dtype=np.int64), self.counts)
        obj = np.array(self.obj, dtype=np.int64)
        order = np.lexsort((step, obj))
        step, obj = step[order], obj[order]
        front = np.array(self.xy, dtype=np.float64).reshape(-1, 2)[order]
        speed = np.array(self.speed, dtype=np.float64)[order]
        raw_heading = sumo_angle_to_heading(np.array(self.angle, dtype=np.float64)[order])
        ids, types, vclasses = list(self.ids), list(self.types), list(self.vclasses)
        lengths = list(self.lengths)
        cut = split_jumps(obj, step, front, speed)
        if cut.any():
            # every piece after a jump becomes an object of its own, numbered after all others
            c = np.cumsum(cut)
            first = np.flatnonzero(np.r_[True, obj[1:] != obj[:-1]])
            c_first = np.repeat(c[first], np.diff(np.r_[first, len(obj)]))
            piece = c - c_first
            parents = obj[cut]
            k_in_parent = piece[cut]
            for p, k in zip(parents.tolist(), k_in_parent.tolist()):
                ids.append(f"{ids[p]}#j{k}")
                types.append(types[p])
                vclasses.append(vclasses[p])
                lengths.append(lengths[p])
            obj = np.where(piece > 0, len(self.ids) + c - 1, obj)
            order = np.lexsort((step, obj))
            step, obj, front, speed, raw_heading = (
                step[order],
                obj[order],
                front[order],
                speed[order],
                raw_heading[order],
            )
        length = np.asarray(lengths, dtype=np.float64)[obj]
        centre, heading = path_boxes(obj, front, raw_heading, length)
        is_ped = np.array([t == ObjectType.PEDESTRIAN for t in types], dtype=bool)[obj]
        # pedestrians: SUMO's walking direction (their 0.3 m box follows their sideways dodges)
        heading = limit_turn_rate(obj, np.where(is_ped, raw_heading, heading))
        direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        centre = np.where(is_ped[:, None], front - 0.5 * length[:, None] * direction, centre)
        empty = np.zeros(0, dtype=np.int64)
        self._snapshot = RunRecord(
            step=step, obj=obj, position=centre, heading=heading, velocity=speed[:, None] * direction,
            speed=speed, object_ids=ids, object_types=types, object_vclass=vclasses,
            num_steps=self.steps, first_step_ns=(self.warm_steps + 1) * STEP_NS,
            lc_obj=empty, lc_step=empty, lc_dir=empty,
        )  # fmt: skip
        return self._snapshot
