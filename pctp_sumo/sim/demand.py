"""Traffic demand for one simulation run: SUMO's randomTrips per class plus a driver-behaviour mix.

Each class (passenger car, bus, truck, motorcycle, bicycle, pedestrian) gets its own randomTrips call
with ``--vehicle-class``/``--pedestrians`` and a departure period of ``1 / (rate * density)`` seconds.
Every class refers to a ``vTypeDistribution`` of ``behaviour_variants`` drivers drawn from the recipe's
ranges (speed factor, imperfection ``sigma``, headway ``tau``, lane-change eagerness), so that the same
situation has several plausible futures. One duarouter call routes all classes; unroutable trips are
dropped, not fatal. All randomness comes from ``seed``.

randomTrips is imported from ``$SUMO_HOME/tools`` and run in-process, with the network parsed once per
worker, because a fresh interpreter per class would cost more than the simulation of a short run.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import subprocess
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import ModuleType

import numpy as np

from pctp_sumo.errors import PctpError
from pctp_sumo.sim.shipped import ShippedRoutes, write_shipped
from pctp_sumo.sim.toolchain import sumo_home

#: SUMO vClass, its vType defaults (length, width in metres; max speed in m/s; gui shape is irrelevant).
CLASSES: dict[str, dict[str, str]] = {
    "passenger": {"vClass": "passenger", "length": "4.5", "width": "1.8", "maxSpeed": "50"},
    "bus": {"vClass": "bus", "length": "12.0", "width": "2.5", "maxSpeed": "25"},
    "truck": {"vClass": "truck", "length": "9.0", "width": "2.4", "maxSpeed": "30"},
    "motorcycle": {"vClass": "motorcycle", "length": "2.2", "width": "0.9", "maxSpeed": "45"},
    "bicycle": {"vClass": "bicycle", "length": "1.6", "width": "0.65", "maxSpeed": "7"},
    "pedestrian": {"vClass": "pedestrian", "length": "0.3", "width": "0.5", "maxSpeed": "2.0"},
}


@dataclass(frozen=True)
class DemandRecipe:
    """Departures per second of each class (before ``density``) and the ranges drivers are drawn from.

    ``parked`` is parked cars per 100 m of kerb on urban roads (speed limit up to 15 m/s), each in a
    SUMO roadside parking area on the rightmost car lane for longer than any run; pedestrians walk
    only on networks with sidewalks (elsewhere SUMO would have them cross junctions in one jump).
    ``speed_factor`` is (mean, std) of the factor on the lane speed limit; the others are uniform
    (low, high) ranges: ``imperfection`` is SUMO's Krauss ``sigma``, ``headway`` its ``tau`` in seconds,
    ``lane_change_eagerness`` scales ``lcSpeedGain`` and ``lcAssertive``.
    """

    density: float = 1.0
    passenger: float = 0.8
    bus: float = 0.03
    truck: float = 0.06
    motorcycle: float = 0.08
    bicycle: float = 0.06
    pedestrian: float = 0.3
    parked: float = 0.0
    fringe_factor: float = 5.0
    behaviour_variants: int = 6
    speed_factor: tuple[float, float] = (1.0, 0.12)
    imperfection: tuple[float, float] = (0.1, 0.8)
    headway: tuple[float, float] = (0.7, 2.0)
    lane_change_eagerness: tuple[float, float] = (0.3, 3.0)

    def __post_init__(self) -> None:
        rates = [self.passenger, self.bus, self.truck, self.motorcycle, self.bicycle, self.pedestrian]
        if self.density <= 0 or min(rates) < 0 or max(rates) == 0 or self.parked < 0:
            raise ValueError("demand: density must be > 0, parked and class rates >= 0, not all zero")
        if self.behaviour_variants < 1:
            raise ValueError("demand: behaviour_variants must be >= 1")
        for name in ("imperfection", "headway", "lane_change_eagerness"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise ValueError(f"demand: {name} must be a (low, high) range with 0 <= low <= high")
        if not 0 <= self.imperfection[1] <= 1:
            raise ValueError("demand: imperfection must lie in [0, 1]")

    def rate(self, cls: str) -> float:
        return float(getattr(self, cls)) * self.density


@lru_cache(maxsize=1)
def _random_trips() -> ModuleType:
    tools = sumo_home() / "tools"
    if str(tools) not in sys.path:
        sys.path.insert(0, str(tools))
    spec = importlib.util.spec_from_file_location("pctp_randomTrips", tools / "randomTrips.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        spec.loader.exec_module(module)
    return module


_NETS: dict[str, object] = {}


def _caching_reader(original: object) -> object:
    def read(path: str, *args: object, **kwargs: object) -> object:
        key = str(path)
        if key not in _NETS:
            _NETS.clear()  # one network at a time per worker is all a run needs
            _NETS[key] = original(path, *args, **kwargs)  # type: ignore[operator]
        return _NETS[key]

    return read


def vtypes_xml(recipe: DemandRecipe, seed: int, classes: list[str]) -> str:
    """``<additional>`` with one vTypeDistribution per class (ids ``<class>dist``)."""
    rng = np.random.default_rng([seed, *(list(CLASSES).index(c) for c in classes)])
    out = ["<additional>"]
    for cls in classes:
        base = CLASSES[cls]
        out.append(f'  <vTypeDistribution id="{cls}dist">')
        for k in range(recipe.behaviour_variants):
            sf = max(0.5, rng.normal(*recipe.speed_factor))
            sigma = rng.uniform(*recipe.imperfection)
            tau = rng.uniform(*recipe.headway)
            eager = rng.uniform(*recipe.lane_change_eagerness)
            attrs = " ".join(f'{k2}="{v}"' for k2, v in base.items())
            if cls == "pedestrian":
                attrs += f' speedFactor="{sf:.3f}"'
            else:
                attrs += (
                    f' speedFactor="{sf:.3f}" speedDev="0.05" sigma="{sigma:.3f}" tau="{tau:.3f}"'
                    f' lcSpeedGain="{eager:.3f}" lcAssertive="{max(1.0, eager):.3f}"'
                )
            out.append(f'    <vType id="{cls}{k}" {attrs} probability="1"/>')
        out.append("  </vTypeDistribution>")
    out.append("</additional>\n")
    return "\n".join(out)


PARKED_PREFIX = "park"
#: Files SUMO must load as additional files (parking areas), not as route files.
AREAS_SUFFIX = ".areas.xml"
#: Room per parked car along the kerb, metres (a 4.5 m car plus gaps).
PARKING_SPACE_M = 6.5


@lru_cache(maxsize=8)
def has_sidewalks(net: Path) -> bool:
    """Whether the network has pedestrian-only lanes (sidewalks), which walking areas join up."""
    return 'allow="pedestrian"' in net.read_text()


def write_parking(net: Path, per_100m: float, seed: int, folder: Path) -> tuple[Path, Path] | None:
    """Roadside parking areas and the cars parked in them: (additional file, route file), or None.

    Edges with a speed limit up to 15 m/s and 30 m of kerb get a Poisson number of parked cars (mean
    ``per_100m`` per 100 m), each a one-edge route with a stop in the area that outlasts the run;
    they depart at t = 0 and are parked before any recording (the warm-up is longer than that).
    """
    rt = _random_trips()
    sumo_net = _caching_reader(rt.sumolib.net.readNet)(str(net))
    rng = np.random.default_rng([seed, 7])
    areas, cars = ["<additional>"], ['<routes>\n  <vType id="parked" vClass="passenger" length="4.5" '
                                     'width="1.8" maxSpeed="10"/>']  # fmt: skip
    for edge in sorted(sumo_net.getEdges(), key=lambda e: e.getID()):  # type: ignore[attr-defined]
        if edge.getFunction() or edge.getSpeed() > 15.0:
            continue
        lane = next((ln for ln in edge.getLanes() if ln.allows("passenger")), None)
        usable = edge.getLength() - 20.0  # clear of the junctions at both ends
        if lane is None or usable < 30.0:
            continue
        n = min(int(rng.poisson(per_100m * usable / 100.0)), int(usable // PARKING_SPACE_M))
        if n == 0:
            continue
        eid = edge.getID()
        room = int(usable // PARKING_SPACE_M)
        areas.append(f'  <parkingArea id="pa.{eid}" lane="{lane.getID()}" startPos="10" '
                     f'endPos="{10 + usable:.1f}" roadsideCapacity="{room}"/>')  # fmt: skip
        for k in range(n):
            cars.append(f'  <vehicle id="{PARKED_PREFIX}.{eid}.{k}" type="parked" depart="0" '
                        f'departPos="stop"><route edges="{eid}"/>'
                        f'<stop parkingArea="pa.{eid}" duration="1000000"/></vehicle>')  # fmt: skip
    if len(cars) == 1:
        return None
    add, rou = folder / f"parking{AREAS_SUFFIX}", folder / "parked.rou.xml"
    add.write_text("\n".join([*areas, "</additional>\n"]))
    rou.write_text("\n".join([*cars, "</routes>\n"]))
    return add, rou


def write_demand(
    net: Path,
    recipe: DemandRecipe,
    seed: int,
    end_s: float,
    folder: Path,
    shipped: tuple[Path, ShippedRoutes] | None = None,
) -> list[Path]:
    """Write the vType file and the routes of all classes into ``folder``; return SUMO's route files.

    randomTrips draws trips per class (``--no-validate``), then one duarouter call routes them all
    with the vType distributions, dropping trips it cannot route. A class the network cannot carry is
    skipped; a network on which nothing can be routed raises PctpError naming duarouter's reason.
    ``shipped`` (the network's own route file and how to use it, ``sim.shipped``) adds its scaled
    departures to duarouter's input and replaces randomTrips for the classes it names.
    """
    rt = _random_trips()
    vtypes = folder / "vtypes.add.xml"
    vtypes.write_text(vtypes_xml(recipe, seed, [c for c in CLASSES if c != "pedestrian"]))
    ped_types = folder / "persons.add.xml"
    ped_types.write_text(vtypes_xml(recipe, seed, ["pedestrian"]))
    trips: list[Path] = []
    walks: list[Path] = []
    replaced: tuple[str, ...] = ()
    if shipped is not None and shipped[1].scale > 0:
        own = folder / "shipped.trips.xml"
        if write_shipped(shipped[0], shipped[1], seed, end_s, own) > 0:
            trips.append(own)
        replaced = shipped[1].replaces
    for k, cls in enumerate(CLASSES):
        rate = recipe.rate(cls)
        if rate <= 0 or cls in replaced or (cls == "pedestrian" and not has_sidewalks(net)):
            continue
        out = folder / f"{cls}.trips.xml"
        args = ["-n", str(net), "-o", str(out), "-b", "0", "-e", f"{end_s:.1f}", "-p", f"{1.0 / rate:.4f}",
                "--seed", str((seed * 7919 + k) % 2**31), "--fringe-factor", str(recipe.fringe_factor),
                "--prefix", cls[:3], "--min-distance", "60", "--binomial", "4", "--no-validate"]  # fmt: skip
        if cls == "pedestrian":
            args += ["--pedestrians", "--max-distance", "1500", "--trip-attributes", f'type="{cls}dist"']
        else:
            args += ["--edge-permission", cls, "--trip-attributes",
                     f'type="{cls}dist" departLane="best" departSpeed="max"']  # fmt: skip
        sink = io.StringIO()
        original = rt.sumolib.net.readNet
        try:
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                rt.sumolib.net.readNet = _caching_reader(original)
                ok = rt.main(rt.get_options(args))
        except SystemExit:
            ok = False
        except Exception as e:  # randomTrips raises plain exceptions on a broken network
            raise PctpError(f"{net}: randomTrips failed for {cls}: {type(e).__name__}: {e}") from None
        finally:
            rt.sumolib.net.readNet = original
        text = out.read_text() if ok and out.is_file() else ""
        if "<person" in text:
            walks.append(out)  # SUMO routes walks itself; duarouter leaves person types unresolved
        elif "<trip" in text:
            trips.append(out)
    if not trips:
        raise PctpError(f"{net}: randomTrips found no vehicle trips (is the network connected?)")
    routes = folder / "routes.rou.xml"
    cmd = [str(sumo_home() / "bin" / "duarouter"), "-n", str(net), "--additional-files", str(vtypes),
           "-r", ",".join(map(str, trips)), "-o", str(routes), "--ignore-errors", "--no-step-log",
           "--no-warnings", "--seed", str(seed % 2**31), "--routing-threads", "1"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0 or not routes.is_file():
        why = next((ln for ln in res.stderr.splitlines() if "rror" in ln), res.stderr.strip()[-200:])
        raise PctpError(f"{net}: duarouter failed: {why or 'no output'}")
    if "<vehicle" not in routes.read_text():
        raise PctpError(f"{net}: duarouter could route none of the trips (is the network connected?)")
    # duarouter writes the drawn vehicle vTypes into the routes file itself
    out = [routes] + ([ped_types, *walks] if walks else [])
    parking = write_parking(net, recipe.parked, seed, folder) if recipe.parked > 0 else None
    if parking is not None:
        out += list(parking)  # the runner passes the *.areas.xml file as an additional file
    return out
