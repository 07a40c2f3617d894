"""SUMO → AV2 conventions and physically possible boxes, in one place.

SUMO reports an object's position as the **centre of its front bumper** (vehicles; persons in the
striping model likewise: their lane position is their front) and its angle in **degrees clockwise from
north** (navigational). AV2 wants the **centre of the box** in metres, the heading in **radians
counter-clockwise from +x**, wrapped to [-π, π), and the velocity as a map-frame vector in m/s.

SUMO's angle is the direction of the lane under the vehicle, which jumps where one lane piece meets
the next (entering and leaving junctions): a bus's angle can swing 0.8 rad in 0.1 s, and a centre
placed half a length behind the front along that angle jumps metres sideways. So a vehicle's box is
built from its front and its back **along the path the front has driven** (``path_boxes``): the back
is the point the front passed ``length`` metres of travel ago (before the first state, straight back
along SUMO's first angle); the centre is their midpoint and the heading points from back to front,
as for a rigid box whose rear follows its front's track. Any heading that would still turn faster
than ``MAX_TURN_RAD`` per 0.1 s step (pedestrians turning at a corner, where SUMO snaps their angle
to the next walking area) is turned at that rate instead (``limit_turn_rate``). A front that moves
further in one step than its speed allows (``split_jumps``) ends the track: what follows is a new
track, as AV2's tracker would give a new id to an object it lost, never a jump inside one track.
"""

from __future__ import annotations

import math

import numpy as np

from pctp_sumo.constants import STEP_S

#: Most heading change per 0.1 s step (3 rad/s: a pedestrian turning on the spot, well inside the
#: 0.4 rad per step that would be impossible).
MAX_TURN_RAD = 0.3
#: A front that moves more than 0.1 s × speed plus this many metres in one step has jumped.
JUMP_SLACK_M = 0.5


def sumo_angle_to_heading(angle_deg: np.ndarray) -> np.ndarray:
    """Compass degrees (0 = north, clockwise) → radians CCW from +x, wrapped to [-π, π)."""
    h = np.radians(90.0 - np.asarray(angle_deg, dtype=np.float64))
    return wrap_angle(h)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Radians wrapped to [-π, π)."""
    return (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def sumo_to_av2(
    front_xy: np.ndarray, angle_deg: np.ndarray, speed: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-state arrays (N,2), (N,), (N,), (N,) from SUMO → (box centre (N,2), heading (N,), velocity (N,2)),
    placing the centre half a length behind the front along SUMO's angle (no path; see ``path_boxes``).
    """
    heading = sumo_angle_to_heading(angle_deg)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    centre = (
        np.asarray(front_xy, dtype=np.float64)
        - (0.5 * np.asarray(length, dtype=np.float64))[:, None] * direction
    )
    velocity = np.asarray(speed, dtype=np.float64)[:, None] * direction
    return centre, heading, velocity


def _firsts(obj: np.ndarray) -> np.ndarray:
    """For rows sorted by object: the index of each row's object's first row."""
    start = np.r_[True, obj[1:] != obj[:-1]]
    return np.maximum.accumulate(np.where(start, np.arange(len(obj)), 0))


def split_jumps(obj: np.ndarray, step: np.ndarray, front: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Rows sorted by (object, step) → a bool per row: True where the track must restart, because the
    front moved more than ``0.1 s × max(speed) + JUMP_SLACK_M`` since the previous step (or the object
    skipped steps)."""
    if len(obj) < 2:
        return np.zeros(len(obj), dtype=bool)
    same = obj[1:] == obj[:-1]
    d = np.linalg.norm(np.diff(front, axis=0), axis=1)
    limit = STEP_S * np.maximum(speed[1:], speed[:-1]) + JUMP_SLACK_M
    cut = same & ((d > limit) | (step[1:] != step[:-1] + 1))
    return np.r_[False, cut]


def path_boxes(
    obj: np.ndarray, front: np.ndarray, heading0: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rows sorted by (object, step), each object's steps consecutive → (box centre (N,2), heading (N,)).

    ``front`` is the front bumper per row, ``heading0`` SUMO's heading per row (only each object's
    first is used, to place the back before the first state) and ``length`` the object length per row.
    The back is interpolated on the front's own polyline at ``arc length - length``, with every object
    searched at once: keys ``object × 1e7 + arc length`` increase through the sorted rows.
    """
    n = len(obj)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0)
    first = _firsts(obj)
    d = np.r_[0.0, np.linalg.norm(np.diff(front, axis=0), axis=1)]
    d[first == np.arange(n)] = 0.0
    cum = np.cumsum(d)
    s = cum - cum[first]
    big = 1e7  # > any arc length plus vehicle length (a run covers < 100 km)
    key = obj.astype(np.float64) * big + s
    target = s - length
    j = np.searchsorted(key, obj * big + target, side="right") - 1
    inside = target >= 0
    j = np.where(inside, np.clip(j, first, n - 1), first)
    k = np.minimum(j + 1, n - 1)
    span = np.where(inside, s[k] - s[j], 1.0)
    u = np.where(inside & (span > 0), (target - s[j]) / np.where(span > 0, span, 1.0), 0.0)
    back = front[j] + u[:, None] * (front[k] - front[j])
    # before the first state: straight back from the first front along SUMO's first heading
    h0 = heading0[first]
    before = np.stack([np.cos(h0), np.sin(h0)], axis=1) * np.where(inside, 0.0, target)[:, None]
    back = np.where(inside[:, None], back, front[first] + before)
    chord = front - back
    heading = np.arctan2(chord[:, 1], chord[:, 0])
    flat = np.hypot(chord[:, 0], chord[:, 1]) < 1e-6  # zero length: keep SUMO's heading
    heading = np.where(flat, heading0, heading)
    return (front + back) / 2, wrap_angle(heading)


def limit_turn_rate(obj: np.ndarray, heading: np.ndarray, max_turn: float = MAX_TURN_RAD) -> np.ndarray:
    """Rows sorted by (object, step) → headings that turn at most ``max_turn`` rad per step, following
    ``heading`` as closely as that allows. Only the stretches after a too-fast turn are walked in
    Python, until the limited heading has caught up; everything else is returned as is."""
    out = np.asarray(heading, dtype=np.float64).copy()
    if len(out) < 2:
        return out
    raw = out.copy()
    same = obj[1:] == obj[:-1]
    fast = np.flatnonzero(same & (np.abs(wrap_angle(np.diff(raw))) > max_turn)) + 1
    n, two_pi, done = len(out), 2 * math.pi, 0
    for i in fast.tolist():
        if i < done:
            continue  # inside a stretch already walked
        while i < n and obj[i] == obj[i - 1]:
            delta = (raw[i] - out[i - 1] + math.pi) % two_pi - math.pi
            if abs(delta) <= max_turn:
                break  # caught up: from here the raw headings stand
            h = out[i - 1] + math.copysign(max_turn, delta)
            out[i] = (h + math.pi) % two_pi - math.pi
            i += 1
        done = i + 1
    return out
