"""Argoverse 2 motion-forecasting concepts as typed values (mirrors ``av2.datasets.motion_forecasting
.data_schema`` and ``av2.map``), shared by the exporter (which writes them) and the reader (which reads
them back, from our files or from real AV2).

Frames and units, everywhere in this module:
- positions are the **centre of the object's box**, in metres, in the scenario's map frame;
- headings are radians, counter-clockwise from the map's +x axis;
- velocities are m/s vectors in the map frame;
- timesteps are integers at 10 Hz, ``0 .. num_timestamps-1``; steps ``< num_observed`` are observed.

Tracks hold per-step arrays instead of AV2's one object per state: a scenario has a few thousand
states, and numpy arrays keep export and feature building fast.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum

import numpy as np

from pctp_sumo.constants import AV2_HISTORY_STEPS, STEP_HZ, STEP_NS  # noqa: F401 (STEP_HZ: part of this module's API)

AV_TRACK_ID = "AV"


class ObjectType(StrEnum):
    """AV2 object types (lowercase strings in the Parquet ``object_type`` column)."""

    VEHICLE = "vehicle"
    PEDESTRIAN = "pedestrian"
    MOTORCYCLIST = "motorcyclist"
    CYCLIST = "cyclist"
    BUS = "bus"
    STATIC = "static"
    BACKGROUND = "background"
    CONSTRUCTION = "construction"
    RIDERLESS_BICYCLE = "riderless_bicycle"
    UNKNOWN = "unknown"


# Index order used for type embeddings (QCNet's order).
OBJECT_TYPES: tuple[ObjectType, ...] = tuple(ObjectType)


class TrackCategory(IntEnum):
    """AV2 track categories (an int64 in the Parquet ``object_category`` column)."""

    TRACK_FRAGMENT = 0
    UNSCORED_TRACK = 1
    SCORED_TRACK = 2
    FOCAL_TRACK = 3


class LaneType(StrEnum):
    VEHICLE = "VEHICLE"
    BIKE = "BIKE"
    BUS = "BUS"


class LaneMarkType(StrEnum):
    DASH_SOLID_YELLOW = "DASH_SOLID_YELLOW"
    DASH_SOLID_WHITE = "DASH_SOLID_WHITE"
    DASHED_WHITE = "DASHED_WHITE"
    DASHED_YELLOW = "DASHED_YELLOW"
    DOUBLE_SOLID_YELLOW = "DOUBLE_SOLID_YELLOW"
    DOUBLE_SOLID_WHITE = "DOUBLE_SOLID_WHITE"
    DOUBLE_DASH_YELLOW = "DOUBLE_DASH_YELLOW"
    DOUBLE_DASH_WHITE = "DOUBLE_DASH_WHITE"
    SOLID_YELLOW = "SOLID_YELLOW"
    SOLID_WHITE = "SOLID_WHITE"
    SOLID_DASH_WHITE = "SOLID_DASH_WHITE"
    SOLID_DASH_YELLOW = "SOLID_DASH_YELLOW"
    SOLID_BLUE = "SOLID_BLUE"
    NONE = "NONE"
    UNKNOWN = "UNKNOWN"


class Behaviour(StrEnum):
    """What the focal agent does in the future window (our label; not an AV2 field)."""

    STRAIGHT = "straight"
    LEFT_TURN = "left_turn"
    RIGHT_TURN = "right_turn"
    U_TURN = "u_turn"
    LANE_CHANGE_LEFT = "lane_change_left"
    LANE_CHANGE_RIGHT = "lane_change_right"
    STOP_AND_GO = "stop_and_go"
    STATIONARY = "stationary"


@dataclass(frozen=True)
class Track:
    """One object's observed states in a scenario.

    Attributes:
        track_id: unique in the scenario, no underscores; the ego is ``"AV"``.
        timesteps: (S,) int64, strictly increasing step indices at which the object is observed.
        position: (S, 2) float64 box centre, metres, map frame.
        heading: (S,) float64 radians CCW from +x, map frame.
        velocity: (S, 2) float64 m/s, map frame.
    """

    track_id: str
    object_type: ObjectType
    category: TrackCategory
    timesteps: np.ndarray
    position: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class Scenario:
    """One AV2 motion-forecasting scenario: tracks over ``num_timestamps`` steps at 10 Hz."""

    scenario_id: str
    tracks: list[Track]
    focal_track_id: str
    city_name: str
    start_timestamp_ns: int
    num_timestamps: int
    num_observed: int = AV2_HISTORY_STEPS

    @property
    def end_timestamp_ns(self) -> int:
        return self.start_timestamp_ns + (self.num_timestamps - 1) * STEP_NS

    @property
    def focal_track(self) -> Track:
        return next(t for t in self.tracks if t.track_id == self.focal_track_id)


@dataclass(frozen=True)
class LaneSegment:
    """A lane segment of the local map. Boundaries and centerline are (P, 3) polylines in metres, map
    frame, pointing in the direction of travel; ``predecessors``/``successors`` may name lanes that are
    outside the local map (as in real AV2)."""

    id: int
    is_intersection: bool
    lane_type: LaneType
    left_boundary: np.ndarray
    right_boundary: np.ndarray
    centerline: np.ndarray
    left_mark_type: LaneMarkType
    right_mark_type: LaneMarkType
    predecessors: list[int] = field(default_factory=list)
    successors: list[int] = field(default_factory=list)
    left_neighbor_id: int | None = None
    right_neighbor_id: int | None = None


@dataclass(frozen=True)
class DrivableArea:
    """An open polygon ((P, 3), metres, map frame): AV2 leaves it unclosed in the file."""

    id: int
    boundary: np.ndarray


@dataclass(frozen=True)
class PedestrianCrossing:
    """A crosswalk given by its two long edges, each (2, 3), roughly parallel and pointing the same way."""

    id: int
    edge1: np.ndarray
    edge2: np.ndarray


@dataclass(frozen=True)
class StaticMap:
    """The local map of one scenario (``log_map_archive_<id>.json``)."""

    lane_segments: dict[int, LaneSegment]
    drivable_areas: dict[int, DrivableArea]
    pedestrian_crossings: dict[int, PedestrianCrossing]
