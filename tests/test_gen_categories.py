"""Track categories and focal behaviour labels on hand-made tracks."""

from __future__ import annotations

import numpy as np
import pytest

from pctp_sumo.scenarios.categories import behaviour, track_category
from pctp_sumo.scenarios.types import Behaviour, ObjectType, TrackCategory

H, T = 50, 110


def arc(turn_deg: float, speed: float = 10.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Straight for the history, then a constant-rate turn of ``turn_deg`` over the future (CCW +)."""
    rate = np.zeros(T)
    rate[H:] = np.radians(turn_deg) / (T - H)
    heading = np.cumsum(rate)
    pos = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], 1) * speed * 0.1, axis=0)
    return pos, heading, np.full(T, speed)


@pytest.mark.parametrize(
    ("turn", "label"),
    [(0, Behaviour.STRAIGHT), (90, Behaviour.LEFT_TURN), (-90, Behaviour.RIGHT_TURN), (180, Behaviour.U_TURN),
     (-175, Behaviour.U_TURN), (20, Behaviour.STRAIGHT)],
)  # fmt: skip
def test_turns(turn: float, label: Behaviour) -> None:
    assert behaviour(*arc(turn), None, H) == label


def test_lane_changes_from_sumo_events() -> None:
    pos, head, spd = arc(0)
    assert behaviour(pos, head, spd, np.array([1]), H) == Behaviour.LANE_CHANGE_LEFT
    assert behaviour(pos, head, spd, np.array([-1, 1]), H) == Behaviour.LANE_CHANGE_RIGHT
    assert behaviour(pos, head, spd, np.array([], dtype=int), H) == Behaviour.STRAIGHT
    assert behaviour(*arc(90), np.array([1]), H) == Behaviour.LEFT_TURN  # a turn wins over a lane change


def test_stop_and_go_and_stationary() -> None:
    pos, head, _ = arc(0)
    spd = np.full(T, 8.0)
    spd[60:80] = 0.0
    assert behaviour(pos, head, spd, None, H) == Behaviour.STOP_AND_GO
    still = np.zeros((T, 2))
    assert behaviour(still, np.zeros(T), np.zeros(T), None, H) == Behaviour.STATIONARY


def test_track_categories() -> None:
    full = np.arange(T)
    late = np.arange(H - 1, T)
    gone = np.arange(0, 80)
    short = np.arange(100, 110)
    cat = lambda steps, ot=ObjectType.VEHICLE: track_category(steps, ot, H, T, 20)  # noqa: E731
    assert cat(full) == TrackCategory.SCORED_TRACK
    assert cat(late) == TrackCategory.SCORED_TRACK
    assert cat(np.arange(H, T)) == TrackCategory.UNSCORED_TRACK  # not seen at the last history step
    assert cat(gone) == TrackCategory.UNSCORED_TRACK
    assert cat(short) == TrackCategory.TRACK_FRAGMENT
    assert cat(full, ObjectType.STATIC) == TrackCategory.UNSCORED_TRACK
    gap = np.concatenate([np.arange(0, 60), np.arange(61, T)])
    assert cat(gap) == TrackCategory.UNSCORED_TRACK  # misses a future step
