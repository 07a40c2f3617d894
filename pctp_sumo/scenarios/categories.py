"""Track categories (as AV2 assigns them) and the focal agent's behaviour label.

Categories, for every track but the focal one and the ego ``"AV"``:
- ``SCORED_TRACK``: a dynamic object observed at the last history step and at every future step;
- ``TRACK_FRAGMENT``: fewer than ``fragment_steps`` observed steps (a short, low-value track);
- ``UNSCORED_TRACK``: everything else (context only).
The ego is ``UNSCORED_TRACK`` and the focal agent ``FOCAL_TRACK``, as in AV2's release.

Behaviour (our label, from the focal agent's *future*), first match wins: ``stationary`` (moves < 1 m),
``u_turn`` (|Δheading| > 150°), ``left_turn`` / ``right_turn`` (Δheading > +35° / < −35°, CCW positive),
``lane_change_left`` / ``lane_change_right`` (SUMO's lane-change output reports a change to the
left / right during the future; turns through junctions are not lane changes), ``stop_and_go``
(slower than 0.5 m/s and faster than 3 m/s within the future), else ``straight``.
"""

from __future__ import annotations

import numpy as np

from pctp_sumo.scenarios.types import Behaviour, ObjectType, TrackCategory

DYNAMIC = {
    ObjectType.VEHICLE,
    ObjectType.PEDESTRIAN,
    ObjectType.MOTORCYCLIST,
    ObjectType.CYCLIST,
    ObjectType.BUS,
}


def track_category(
    steps: np.ndarray, object_type: ObjectType, num_observed: int, num_steps: int, fragment_steps: int
) -> TrackCategory:
    """Category of a non-focal, non-ego track observed at ``steps`` (sorted ints in [0, num_steps))."""
    n_future = num_steps - num_observed
    if (
        object_type in DYNAMIC
        and len(steps) >= n_future + 1
        and steps[-(n_future + 1)] == num_observed - 1
        and steps[-1] == num_steps - 1
    ):
        return TrackCategory.SCORED_TRACK
    if len(steps) < fragment_steps:
        return TrackCategory.TRACK_FRAGMENT
    return TrackCategory.UNSCORED_TRACK


def behaviour(
    position: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    lane_changes: np.ndarray | None,
    num_observed: int,
) -> Behaviour:
    """Label a fully observed track: (T,2) positions, (T,) headings and speeds, and the directions
    (+1 left, -1 right, in time order) of the lane changes SUMO reported during its future."""
    fut = slice(num_observed - 1, None)
    p = position[fut]
    if np.linalg.norm(np.diff(p, axis=0), axis=1).sum() < 1.0:
        return Behaviour.STATIONARY
    h = np.unwrap(heading[fut])
    dh = float(h[-1] - h[0])
    if abs(dh) > np.radians(150):
        return Behaviour.U_TURN
    if dh > np.radians(35):
        return Behaviour.LEFT_TURN
    if dh < -np.radians(35):
        return Behaviour.RIGHT_TURN
    if lane_changes is not None and len(lane_changes):
        return Behaviour.LANE_CHANGE_LEFT if lane_changes[0] > 0 else Behaviour.LANE_CHANGE_RIGHT
    s = speed[fut]
    if s.min() < 0.5 and s.max() > 3.0:
        return Behaviour.STOP_AND_GO
    return Behaviour.STRAIGHT
