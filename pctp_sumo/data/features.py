"""One scenario + its map → ``SceneFeatures`` (QCNet's inputs, in plain numpy), and the frame helpers.

Agents: every track observed at some step ``< num_history`` (QCNet's ``predict_unseen_agents=False``),
in track-id order. History arrays stay in the map frame with raw per-step validity; the future is
expressed in each agent's frame at ``t = num_history - 1`` and is valid only for agents valid at that
step (QCNet's ``predict_mask``, not the reference PCTP code's ``valid_mask``, which trains on agents
without a current pose and so on targets in absolute map coordinates).

Map (as QCNet builds it from ``ArgoverseStaticMap``; drivable areas are not used):
- one polygon per lane segment, at its first centerline point, oriented along its first centerline
  segment; points are the segment starts of the left boundary, right boundary and centerline, each
  with the segment's direction and length, typed by lane mark (boundaries) or CENTERLINE;
- two polygons per crosswalk, one per crossing direction, from the midpoints of the edges' ends;
  points are the two edges (CROSSWALK) and a ~2 m-spaced midline (CENTERLINE), flipped for the
  reverse direction;
- edges ``(source, target)`` from the lane topology: predecessor → lane (PRED), successor → lane
  (SUCC), left/right neighbour → lane (LEFT/RIGHT); references to lanes outside the local map dropped.

All polylines are concatenated once and differenced in one go, which is what keeps a scenario at a few
milliseconds instead of QCNet's ~76 ms of per-lane torch calls.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from pctp_sumo.constants import AV2_HISTORY_STEPS
from pctp_sumo.data.batch import (
    EDGE_LEFT,
    EDGE_PRED,
    EDGE_RIGHT,
    EDGE_SUCC,
    POINT_TYPE_CENTERLINE,
    POINT_TYPE_CROSSWALK,
    SceneFeatures,
)
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.types import OBJECT_TYPES, LaneMarkType, LaneType, Scenario, StaticMap

FEATURES_VERSION = 1  # bump when SceneFeatures' content changes: it invalidates every cache
_TYPE_INDEX = {t: i for i, t in enumerate(OBJECT_TYPES)}
_MARK_INDEX = {m: i for i, m in enumerate(LaneMarkType)}
_LANE_TYPE_INDEX = {t: i for i, t in enumerate(LaneType)}
_POLYGON_PEDESTRIAN = 3
_INTERSECTION_UNKNOWN = 2
_SIDE_LEFT, _SIDE_RIGHT, _SIDE_CENTER = 0, 1, 2


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def build_features(
    scenario: Scenario, static_map: StaticMap, num_history: int = AV2_HISTORY_STEPS
) -> SceneFeatures:
    """Features of one scenario; the future keeps every recorded step (horizons are cut at collate)."""
    agents = _agent_features(scenario, num_history)
    return SceneFeatures(scenario_id=scenario.scenario_id, **agents, **_map_features(static_map))


def _agent_features(scenario: Scenario, H: int) -> dict:
    tracks = [t for t in scenario.tracks if len(t.timesteps) and t.timesteps[0] < H]
    ids = [t.track_id for t in tracks]
    if scenario.focal_track_id not in ids:
        raise PctpError(
            f"scenario {scenario.scenario_id}: focal track {scenario.focal_track_id!r} is not observed "
            f"in the first {H} steps"
        )
    N, T = len(tracks), scenario.num_timestamps
    if H >= T:
        raise PctpError(
            f"scenario {scenario.scenario_id}: num_history = {H} steps leaves no future of its {T} recorded "
            "steps; lower train.num_history"
        )
    pos = np.zeros((N, T, 2), np.float64)
    vel = np.zeros((N, T, 2), np.float64)
    head = np.zeros((N, T), np.float64)
    valid = np.zeros((N, T), bool)
    for i, t in enumerate(tracks):
        s = t.timesteps
        pos[i, s], vel[i, s], head[i, s], valid[i, s] = t.position, t.velocity, t.heading, True
    current = valid[:, H - 1]
    origin = np.where(current[:, None], pos[:, H - 1], 0.0)
    theta = np.where(current, head[:, H - 1], 0.0)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    d = pos[:, H:] - origin[:, None]
    target = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)
    target_valid = valid[:, H:] & current[:, None]
    target[~target_valid] = 0.0
    return dict(
        track_ids=ids,
        focal_index=ids.index(scenario.focal_track_id),
        agent_position=pos[:, :H].astype(np.float32),
        agent_heading=head[:, :H].astype(np.float32),
        agent_velocity=vel[:, :H].astype(np.float32),
        agent_valid=valid[:, :H].copy(),
        agent_type=np.array([_TYPE_INDEX[t.object_type] for t in tracks], np.int64),
        agent_category=np.array([int(t.category) for t in tracks], np.int64),
        origin=origin.astype(np.float32),
        theta=theta.astype(np.float32),
        target=target.astype(np.float32),
        target_valid=target_valid,
    )


def _map_features(static_map: StaticMap) -> dict:
    lanes = list(static_map.lane_segments.values())
    crossings = list(static_map.pedestrian_crossings.values())
    L, C = len(lanes), len(crossings)
    M = L + 2 * C
    pl_pos = np.zeros((M, 2))
    pl_orient = np.zeros(M)
    pl_type = np.full(M, _POLYGON_PEDESTRIAN, np.int64)
    pl_inter = np.full(M, _INTERSECTION_UNKNOWN, np.int64)
    # Every polyline with the (type, side, polygon) its points take; differenced together below.
    lines: list[np.ndarray] = []
    meta: list[tuple[int, int, int]] = []
    for i, lane in enumerate(lanes):
        cl = lane.centerline[:, :2]
        pl_pos[i] = cl[0]
        if len(cl) > 1:
            pl_orient[i] = math.atan2(cl[1, 1] - cl[0, 1], cl[1, 0] - cl[0, 0])
        pl_type[i] = _LANE_TYPE_INDEX[lane.lane_type]
        pl_inter[i] = int(lane.is_intersection)
        lines += [lane.left_boundary[:, :2], lane.right_boundary[:, :2], cl]
        meta += [
            (_MARK_INDEX[lane.left_mark_type], _SIDE_LEFT, i),
            (_MARK_INDEX[lane.right_mark_type], _SIDE_RIGHT, i),
            (POINT_TYPE_CENTERLINE, _SIDE_CENTER, i),
        ]
    for j, cw in enumerate(crossings):
        e1, e2 = cw.edge1[:, :2], cw.edge2[:, :2]
        start, end = (e1[0] + e2[0]) / 2, (e1[-1] + e2[-1]) / 2
        fwd, rev = L + j, L + C + j
        pl_pos[fwd], pl_pos[rev] = start, end
        pl_orient[fwd] = math.atan2(end[1] - start[1], end[0] - start[0])
        pl_orient[rev] = math.atan2(start[1] - end[1], start[0] - end[0])
        # Which edge is on the left of the crossing direction (QCNet's side_to_directed_lineseg).
        mid1 = (e1[0] + e1[-1]) / 2
        cross = (end[0] - start[0]) * (mid1[1] - start[1]) - (end[1] - start[1]) * (mid1[0] - start[0])
        left, right = (e1, e2) if cross > 0 else (e2, e1)
        n_mid = math.ceil(float(np.linalg.norm(end - start)) / 2.0) + 1
        mid = np.linspace(start, end, max(n_mid, 2))
        lines += [left, right, mid, right[::-1], left[::-1], mid[::-1]]
        meta += [
            (POINT_TYPE_CROSSWALK, _SIDE_LEFT, fwd),
            (POINT_TYPE_CROSSWALK, _SIDE_RIGHT, fwd),
            (POINT_TYPE_CENTERLINE, _SIDE_CENTER, fwd),
            (POINT_TYPE_CROSSWALK, _SIDE_LEFT, rev),
            (POINT_TYPE_CROSSWALK, _SIDE_RIGHT, rev),
            (POINT_TYPE_CENTERLINE, _SIDE_CENTER, rev),
        ]
    if lines:
        pts = np.concatenate(lines)
        n_seg = np.array([max(len(x) - 1, 0) for x in lines])
        is_start = np.ones(len(pts), bool)
        is_start[np.cumsum([len(x) for x in lines]) - 1] = False  # the last point of each polyline
        vec = np.diff(pts, axis=0, append=pts[-1:])[is_start]
        start_pts = pts[is_start]
        m = np.array(meta, np.int64).reshape(-1, 3)
        pt_type, pt_side, pt_polygon = (np.repeat(m[:, k], n_seg) for k in range(3))
    else:
        start_pts = vec = np.zeros((0, 2))
        pt_type = pt_side = pt_polygon = np.zeros(0, np.int64)
    return dict(
        polygon_position=pl_pos.astype(np.float32),
        polygon_orientation=pl_orient.astype(np.float32),
        polygon_type=pl_type,
        polygon_is_intersection=pl_inter,
        point_position=start_pts.astype(np.float32),
        point_orientation=np.arctan2(vec[:, 1], vec[:, 0]).astype(np.float32),
        point_magnitude=np.linalg.norm(vec, axis=1).astype(np.float32),
        point_type=pt_type.astype(np.int64),
        point_side=pt_side.astype(np.int64),
        point_polygon=pt_polygon.astype(np.int64),
        **_lane_edges(static_map),
    )


def _lane_edges(static_map: StaticMap) -> dict:
    index = {lane_id: i for i, lane_id in enumerate(static_map.lane_segments)}
    src: list[int] = []
    dst: list[int] = []
    kind: list[int] = []
    for i, lane in enumerate(static_map.lane_segments.values()):
        related = [(p, EDGE_PRED) for p in lane.predecessors] + [(s, EDGE_SUCC) for s in lane.successors]
        if lane.left_neighbor_id is not None:
            related.append((lane.left_neighbor_id, EDGE_LEFT))
        if lane.right_neighbor_id is not None:
            related.append((lane.right_neighbor_id, EDGE_RIGHT))
        for other, k in related:
            j = index.get(other)
            if j is not None:
                src.append(j)
                dst.append(i)
                kind.append(k)
    return dict(
        polygon_edge_index=np.array([src, dst], np.int64).reshape(2, -1),
        polygon_edge_type=np.array(kind, np.int64),
    )


def to_map_frame(loc, origin, theta):
    """Agent-frame positions (..., F, 2) → map frame, given per-row ``origin`` (..., 2) and ``theta``
    (...,) of the frame (numpy or torch, matching ``target``'s frame in ``SceneFeatures``)."""
    lib = torch if isinstance(loc, torch.Tensor) else np
    c, s = lib.cos(theta)[..., None], lib.sin(theta)[..., None]
    x, y = loc[..., 0], loc[..., 1]
    return lib.stack([c * x - s * y, s * x + c * y], -1) + origin[..., None, :]


def to_agent_frame(xy, origin, theta):
    """Inverse of ``to_map_frame``."""
    lib = torch if isinstance(xy, torch.Tensor) else np
    c, s = lib.cos(theta)[..., None], lib.sin(theta)[..., None]
    d = xy - origin[..., None, :]
    return lib.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)
