"""A network's AV2 map elements, precomputed once, and the local map of one scenario.

``NetworkMap.from_net_xml`` turns a SUMO ``.net.xml`` into AV2 elements:
- every lane that carries vehicles, bikes or buses (sidewalks excluded) becomes a lane segment, and
  so does every junction connection (``is_intersection``), as in AV2: SUMO's chained internal lane
  pieces of one connection are merged into one segment; boundaries are the centerline offset by ±width/2;
  left/right neighbours are the adjacent lanes of the same edge (SUMO's index 0 is the rightmost);
  successors/predecessors follow SUMO's connections (through the internal lanes);
- each junction shape and each road's outline (outer boundaries of its lanes) is a drivable area;
- each pedestrian crossing becomes a crosswalk with its two long edges.

Each element's JSON is serialised once (bytes) along with its bounding box; a scenario's map is the
elements whose box lies within ``radius`` of any of the scenario's positions, joined as bytes — so a
local map costs a vectorised distance test and a ``b",".join``, not a JSON encode.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.export import area_record, crossing_record, lane_record
from pctp_sumo.scenarios.types import (
    DrivableArea,
    LaneMarkType,
    LaneSegment,
    LaneType,
    PedestrianCrossing,
)

AREA_ID_BASE = 1_000_000
CROSSING_ID_BASE = 2_000_000


def _shape(text: str) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")[:2]] for p in text.split()], dtype=np.float64)


def offset_polyline(line: np.ndarray, offset: float) -> np.ndarray:
    """Shift a (P, 2) polyline sideways by ``offset`` metres (positive = left of travel)."""
    d = np.diff(line, axis=0)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    d = d / np.maximum(n, 1e-9)
    seg_normal = np.stack([-d[:, 1], d[:, 0]], axis=1)
    normal = np.empty_like(line)
    normal[0], normal[-1] = seg_normal[0], seg_normal[-1]
    if len(line) > 2:
        mid = seg_normal[:-1] + seg_normal[1:]
        normal[1:-1] = mid / np.maximum(np.linalg.norm(mid, axis=1, keepdims=True), 1e-9)
    return line + offset * normal


def _lane_type(allow: str, disallow: str) -> LaneType | None:
    classes = set(allow.split())
    if classes == {"pedestrian"} or (classes and classes <= {"pedestrian", "delivery"}):
        return None  # sidewalk
    if classes and classes <= {"bicycle"}:
        return LaneType.BIKE
    if classes and classes <= {"bus", "coach", "taxi", "emergency", "authority", "army", "vip"}:
        return LaneType.BUS
    if not classes and "passenger" in disallow.split() and "bicycle" not in disallow.split():
        return LaneType.BIKE
    return LaneType.VEHICLE


@dataclass
class NetworkMap:
    """All AV2 map elements of one network as JSON fragments with bounding boxes (metres, net frame)."""

    lane_json: list[bytes]
    lane_ids: np.ndarray
    lane_box: np.ndarray  # (L, 4) xmin, ymin, xmax, ymax
    area_json: list[bytes]
    area_box: np.ndarray
    crossing_json: list[bytes]
    crossing_box: np.ndarray
    sumo_lane_index: dict[str, int]  # SUMO lane id → AV2 lane id

    @classmethod
    def from_net_xml(cls, path: Path) -> NetworkMap:
        try:
            root = ET.parse(path).getroot()
        except (ET.ParseError, OSError) as e:
            raise PctpError(f"{path}: not a readable SUMO network: {e}") from None
        if root.tag != "net":
            raise PctpError(f"{path}: not a SUMO network (root element <{root.tag}>)")
        lanes: list[dict] = []
        crossings: list[tuple[np.ndarray, float]] = []
        edges: dict[str, list[dict]] = {}
        pairs: set[tuple[str, str]] = set()
        for edge in root.iter("edge"):
            func = edge.get("function", "normal")
            if func == "crossing":
                for ln in edge.iter("lane"):
                    crossings.append((_shape(ln.get("shape", "")), float(ln.get("width", "4"))))
                continue
            if func not in ("normal", "internal"):
                continue
            if func == "normal":
                pairs.add((edge.get("from", ""), edge.get("to", "")))
            kept = []
            for ln in edge.iter("lane"):
                lt = _lane_type(ln.get("allow", ""), ln.get("disallow", ""))
                shape = _shape(ln.get("shape", ""))
                if lt is None or len(shape) < 2:
                    continue
                kept.append({
                    "sumo": ln.get("id"), "index": int(ln.get("index", "0")), "type": lt, "shape": shape,
                    "width": float(ln.get("width", "3.2")), "internal": func == "internal",
                    "edge": edge.get("id"), "from": edge.get("from", ""), "to": edge.get("to", ""),
                })  # fmt: skip
            kept.sort(key=lambda r: r["index"])
            edges[edge.get("id", "")] = kept
            lanes.extend(kept)
        if not lanes:
            raise PctpError(f"{path}: network has no drivable lanes")
        # SUMO splits a junction connection that waits inside the junction (a left turn) into
        # chained internal lanes; AV2 has one lane segment per connection, so a chain becomes one
        # segment under its first piece's id, its shapes joined
        nxt: dict[str, list[str]] = {}
        for c in root.iter("connection"):
            src = f"{c.get('from')}_{c.get('fromLane')}"
            dst = c.get("via") or f"{c.get('to')}_{c.get('toLane')}"
            if dst not in nxt.setdefault(src, []):
                nxt[src].append(dst)
        by_sumo = {r["sumo"]: r for r in lanes}
        later = {n for src, ns in nxt.items() if src.startswith(":") for n in ns if n.startswith(":")}
        lanes = sorted((r for r in lanes if r["sumo"] not in later), key=lambda r: r["sumo"])
        last: dict[str, str] = {}
        for r in lanes:
            if not r["internal"]:
                continue
            piece, shapes = r["sumo"], [r["shape"]]
            while len(nxt.get(piece, [])) == 1 and nxt[piece][0] in by_sumo and nxt[piece][0] in later:
                piece = nxt[piece][0]
                s2 = by_sumo[piece]["shape"]
                shapes.append(s2[1:] if np.allclose(s2[0], shapes[-1][-1], atol=0.05) else s2)
            last[r["sumo"]] = piece
            r["shape"] = np.concatenate(shapes)
        ids = {r["sumo"]: i for i, r in enumerate(lanes)}
        succ: dict[int, list[int]] = {i: [] for i in range(len(lanes))}
        pred: dict[int, list[int]] = {i: [] for i in range(len(lanes))}
        for r in lanes:
            i = ids[r["sumo"]]
            for n in nxt.get(last.get(r["sumo"], r["sumo"]), []):
                if n in ids and ids[n] not in succ[i]:
                    succ[i].append(ids[n])
                    pred[ids[n]].append(i)
        for e, kept in edges.items():
            edges[e] = [r for r in kept if r["sumo"] in ids]
        lane_json, lane_box = [], []
        for r in lanes:
            i = ids[r["sumo"]]
            same = edges[r["edge"]]
            pos = next(k for k, s in enumerate(same) if s["sumo"] == r["sumo"])
            right = ids[same[pos - 1]["sumo"]] if pos > 0 else None
            left = ids[same[pos + 1]["sumo"]] if pos + 1 < len(same) else None
            two_way = (r["to"], r["from"]) in pairs
            if r["internal"]:
                lmark = rmark = LaneMarkType.NONE
            else:
                lmark = LaneMarkType.DASHED_WHITE if left is not None else (
                    LaneMarkType.DOUBLE_SOLID_YELLOW if two_way else LaneMarkType.SOLID_WHITE)  # fmt: skip
                rmark = LaneMarkType.DASHED_WHITE if right is not None else LaneMarkType.SOLID_WHITE
            c = r["shape"]
            seg = LaneSegment(
                id=i, is_intersection=r["internal"], lane_type=r["type"],
                left_boundary=offset_polyline(c, r["width"] / 2),
                right_boundary=offset_polyline(c, -r["width"] / 2),
                centerline=c, left_mark_type=lmark, right_mark_type=rmark,
                predecessors=sorted(pred[i]), successors=sorted(succ[i]),
                left_neighbor_id=left, right_neighbor_id=right,
            )  # fmt: skip
            lane_json.append(orjson.dumps(lane_record(seg)))
            pts = np.concatenate([seg.left_boundary, seg.right_boundary])
            lane_box.append([*pts.min(axis=0), *pts.max(axis=0)])
        areas: list[np.ndarray] = []
        for j in root.iter("junction"):
            if j.get("type") != "internal" and j.get("shape"):
                s = _shape(j.get("shape", ""))
                if len(s) >= 3:
                    areas.append(s[:-1] if np.allclose(s[0], s[-1]) and len(s) > 3 else s)
        for kept in edges.values():
            if kept and not kept[0]["internal"]:
                outer_r = offset_polyline(kept[0]["shape"], -kept[0]["width"] / 2)
                outer_l = offset_polyline(kept[-1]["shape"], kept[-1]["width"] / 2)
                areas.append(np.concatenate([outer_r, outer_l[::-1]]))
        area_json = [
            orjson.dumps(area_record(DrivableArea(AREA_ID_BASE + k, a))) for k, a in enumerate(areas)
        ]
        area_box = [[*a.min(axis=0), *a.max(axis=0)] for a in areas]
        crossing_json, crossing_box = [], []
        for k, (c, w) in enumerate(crossings):
            if len(c) < 2:
                continue
            a, b = c[0], c[-1]
            e1 = offset_polyline(np.stack([a, b]), w / 2)
            e2 = offset_polyline(np.stack([a, b]), -w / 2)
            crossing_json.append(
                orjson.dumps(crossing_record(PedestrianCrossing(CROSSING_ID_BASE + k, e1, e2)))
            )
            pts = np.concatenate([e1, e2])
            crossing_box.append([*pts.min(axis=0), *pts.max(axis=0)])
        return cls(
            lane_json=lane_json, lane_ids=np.arange(len(lanes)), lane_box=np.array(lane_box),
            area_json=area_json, area_box=np.array(area_box).reshape(-1, 4),
            crossing_json=crossing_json, crossing_box=np.array(crossing_box).reshape(-1, 4),
            sumo_lane_index=ids,
        )  # fmt: skip

    def __post_init__(self) -> None:
        # '"<id>":{...}' once per element, so a local map is a bytes join
        self._keyed = [[b'"%d":%s' % (_id_of(f), f) for f in frags]
                       for frags in (self.crossing_json, self.lane_json, self.area_json)]  # fmt: skip

    def local_map_json(self, points: np.ndarray, radius: float) -> bytes:
        """AV2 map JSON of the elements within ``radius`` metres of any of ``points`` ((P, 2), metres):
        AV2's local map is everything within 100 m of the ego's trajectory, so ``points`` are the
        ego's positions (one per step: an exact point-to-box test is cheap)."""
        snapped, r = np.asarray(points, dtype=np.float64), radius
        parts = []
        for key, keyed, box in (
            (b"pedestrian_crossings", self._keyed[0], self.crossing_box),
            (b"lane_segments", self._keyed[1], self.lane_box),
            (b"drivable_areas", self._keyed[2], self.area_box),
        ):
            keep = _near_boxes(box, snapped, r)
            parts.append(b'"%s":{%s}' % (key, b",".join([keyed[k] for k in keep])))
        return b"{" + b",".join(parts) + b"}"


def _id_of(fragment: bytes) -> int:
    # every fragment starts with {"id":<int>, (lane_record & co. put "id" first)
    return int(fragment[6 : fragment.index(b",")])


def _near_boxes(box: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Indices of boxes within ``radius`` of any point (exact point-to-box distance)."""
    if len(box) == 0 or len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    # boxes clear of the points' own bounding box (+radius) cannot be near any point
    lo, hi = points.min(axis=0) - radius, points.max(axis=0) + radius
    cand = np.flatnonzero(
        (box[:, 2] >= lo[0]) & (box[:, 0] <= hi[0]) & (box[:, 3] >= lo[1]) & (box[:, 1] <= hi[1])
    )
    box = box[cand]
    px, py = points[:, 0][None, :], points[:, 1][None, :]
    dx = np.maximum(np.maximum(box[:, 0:1] - px, px - box[:, 2:3]), 0.0)
    dy = np.maximum(np.maximum(box[:, 1:2] - py, py - box[:, 3:4]), 0.0)
    near = (dx * dx + dy * dy <= radius * radius).any(axis=1)
    return cand[near]
