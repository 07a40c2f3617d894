"""A network's own calibrated demand (RESCO's ``.rou.xml``), cut to one run and scaled.

The shipped file covers a period of the real day (an hour of TAPAS Cologne or InTAS traffic). Each
run takes a window of it as long as the run, starting at an offset drawn from the run's seed, and
shifts those departures to start at 0. ``scale`` thins or densifies: every shipped vehicle departs
``floor(scale)`` times, plus once more with probability ``scale - floor(scale)``; the extra copies
depart up to ``jitter_s`` seconds after the original, so they do not share its departure slot.
Vehicle types become the recipe's driver mixes for the vehicle's class (``<class>dist``), so shipped
traffic has the same behaviour variety as randomTrips traffic. All randomness comes from the seed.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from pctp_sumo.errors import PctpError

#: The vehicle classes with a driver mix in ``sim.demand.CLASSES``; anything else drives as a car.
_MIXED_CLASSES: Final = ("passenger", "bus", "truck", "motorcycle", "bicycle")
#: The classes whose randomTrips draw the shipped routes replace by default (RESCO ships motor
#: traffic only, so bicycles and pedestrians still come from randomTrips).
MOTOR_CLASSES: Final = ("passenger", "bus", "truck", "motorcycle")
#: Departure elements of a route file (flows and persons are not used by RESCO and are dropped).
_DEPARTURES: Final = ("vehicle", "trip")


@dataclass(frozen=True)
class ShippedRoutes:
    """How a network's shipped routes are used: ``scale`` departures per shipped vehicle (0: not
    used, randomTrips draws the vehicles instead; 0.5 thins to half, 2.0 doubles), extra copies
    departing up to ``jitter_s`` seconds after the original; randomTrips draws no trips of the
    ``replaces`` classes where the shipped routes are used."""

    scale: float = 1.0
    jitter_s: float = 20.0
    replaces: tuple[str, ...] = MOTOR_CLASSES

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise ValueError(f"shipped_routes: scale must be a finite number >= 0, got {self.scale}")
        if not (math.isfinite(self.jitter_s) and self.jitter_s >= 0):
            raise ValueError(f"shipped_routes: jitter_s must be a finite number >= 0, got {self.jitter_s}")
        unknown = sorted(set(self.replaces) - {*MOTOR_CLASSES, "bicycle", "pedestrian"})
        if unknown:
            raise ValueError(f"shipped_routes: replaces names an unknown class {unknown[0]!r}")


def _class_of(vtypes: dict[str, str], vtype: str | None) -> str:
    cls = vtypes.get(vtype or "", "passenger")
    return cls if cls in _MIXED_CLASSES else "passenger"


def write_shipped(source: Path, how: ShippedRoutes, seed: int, end_s: float, out: Path) -> int:
    """Write ``out``: the departures of one run (``0 .. end_s`` s) cut from ``source`` and scaled;
    return how many. A source that is not a readable route file raises PctpError naming it."""
    try:
        root = ET.parse(source).getroot()
    except (ET.ParseError, OSError) as e:
        raise PctpError(f"{source}: not a readable SUMO route file: {e}") from None
    vtypes = {t.get("id", ""): t.get("vClass", "passenger") for t in root.iter("vType")}
    routes = [r for r in root if r.tag == "route"]  # named routes that vehicles refer to by id
    departures = [e for e in root if e.tag in _DEPARTURES and e.get("depart", "").replace(".", "").isdigit()]
    if not departures:
        raise PctpError(f"{source}: no vehicles or trips with a numeric depart time")
    times = np.array([float(e.get("depart", "0")) for e in departures])
    rng = np.random.default_rng([seed, 11])
    first, last = float(times.min()), float(times.max())
    offset = first + rng.uniform(0.0, max(last - first - end_s, 0.0))
    whole, frac = math.floor(how.scale), how.scale - math.floor(how.scale)
    drawn: list[tuple[float, int, ET.Element]] = []
    for k, (elem, t) in enumerate(zip(departures, times)):
        extra, jitters = rng.random(), rng.uniform(0.0, how.jitter_s, size=whole + 1)
        if not offset <= t < offset + end_s:
            continue
        copies = whole + (1 if extra < frac else 0)
        for c in range(copies):
            depart = t - offset + (jitters[c] if c else 0.0)
            if depart >= end_s:
                continue
            e = ET.Element(elem.tag, dict(elem.attrib))
            e.extend(list(elem))
            e.attrib.pop("arrival", None)  # cutRoutes' note of the original arrival, not a SUMO attribute
            e.set("id", f"{elem.get('id')}.{c}" if c else str(elem.get("id")))
            e.set("type", f"{_class_of(vtypes, elem.get('type'))}dist")
            e.set("depart", f"{depart:.2f}")
            drawn.append((depart, k * (whole + 2) + c, e))
    drawn.sort(key=lambda d: (d[0], d[1]))
    doc = ET.Element("routes")
    doc.extend(routes)
    doc.extend(e for _, _, e in drawn)
    ET.indent(doc)
    out.write_bytes(ET.tostring(doc, encoding="utf-8", xml_declaration=True))
    return len(drawn)
