"""The tensors that flow from the data pipeline into every model: the contract between them.

``SceneFeatures`` is one scenario (what the cache stores, with the **full recorded future**);
``Batch`` is several scenes concatenated along the agent / polygon / point axes with scene-index
vectors, the way PyG batches graphs, so no padding is needed.

Frames and units:
- ``agent_position``/``agent_heading``/``agent_velocity`` and all map positions/orientations are in
  the scenario's **map frame** (metres, radians CCW from +x, m/s). Models use them only through
  relative features (distances, angles), so they are roto-translation invariant.
- ``target`` is the future in **each agent's own frame at its last observed step**: origin at
  ``origin`` (its position at ``t = num_history - 1``), x axis along ``theta``. Predictions are in the
  same frame; ``to_map_frame`` in ``pctp_sumo.data.features`` takes them back.

Categorical indices:
- ``agent_type``: index into ``pctp_sumo.scenarios.types.OBJECT_TYPES`` (10 values).
- ``agent_category``: ``TrackCategory`` value (0..3).
- ``polygon_type``: 0 VEHICLE, 1 BIKE, 2 BUS, 3 PEDESTRIAN.
- ``polygon_is_intersection``: 0 False, 1 True, 2 unknown (crosswalks).
- ``point_type``: 0..14 ``LaneMarkType`` in declaration order, 15 CROSSWALK, 16 CENTERLINE.
- ``point_side``: 0 LEFT, 1 RIGHT, 2 CENTER.
- ``polygon_edge_type``: 1 PRED, 2 SUCC, 3 LEFT, 4 RIGHT (0 is reserved for "no relation").
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

POLYGON_TYPES = ("VEHICLE", "BIKE", "BUS", "PEDESTRIAN")
NUM_POINT_TYPES = 17
POINT_TYPE_CROSSWALK = 15
POINT_TYPE_CENTERLINE = 16
EDGE_PRED, EDGE_SUCC, EDGE_LEFT, EDGE_RIGHT = 1, 2, 3, 4


@dataclass
class SceneFeatures:
    """One scenario as arrays (numpy in the cache, torch after ``Batch.collate``).

    Shapes: N agents, H history steps, F recorded future steps, M polygons, P points, E map edges.
    """

    scenario_id: str
    track_ids: list[str]  # (N,) in agent order
    focal_index: int  # index of the focal track among the N agents
    # agents — history, map frame
    agent_position: np.ndarray  # (N, H, 2) float32
    agent_heading: np.ndarray  # (N, H) float32
    agent_velocity: np.ndarray  # (N, H, 2) float32
    agent_valid: np.ndarray  # (N, H) bool, raw per-step validity
    agent_type: np.ndarray  # (N,) int64
    agent_category: np.ndarray  # (N,) int64
    # agents — future, agent frame at the last observed step
    origin: np.ndarray  # (N, 2) float32, map-frame position at t = H-1 (zeros if not valid there)
    theta: np.ndarray  # (N,) float32, map-frame heading at t = H-1
    target: np.ndarray  # (N, F, 2) float32, zeros where not valid
    target_valid: np.ndarray  # (N, F) bool; False for every agent not valid at t = H-1 (predict mask)
    # map — polygons (lane segments, two per crosswalk) and their points (segment starts)
    polygon_position: np.ndarray  # (M, 2) float32
    polygon_orientation: np.ndarray  # (M,) float32
    polygon_type: np.ndarray  # (M,) int64
    polygon_is_intersection: np.ndarray  # (M,) int64
    point_position: np.ndarray  # (P, 2) float32
    point_orientation: np.ndarray  # (P,) float32
    point_magnitude: np.ndarray  # (P,) float32, segment length in metres
    point_type: np.ndarray  # (P,) int64
    point_side: np.ndarray  # (P,) int64
    point_polygon: np.ndarray  # (P,) int64, index of the point's polygon in this scene
    polygon_edge_index: np.ndarray  # (2, E) int64, rows (source, target) polygon indices
    polygon_edge_type: np.ndarray  # (E,) int64

    @property
    def num_future(self) -> int:
        return int(self.target.shape[1])


# Every array field of SceneFeatures, grouped by the per-scene element count along whose axis it is
# concatenated: the one list that ``Batch.collate`` and the feature cache both follow.
FIELD_GROUPS: dict[str, tuple[str, ...]] = {
    "agent": (
        "agent_position",
        "agent_heading",
        "agent_velocity",
        "agent_valid",
        "agent_type",
        "agent_category",
        "origin",
        "theta",
        "target",
        "target_valid",
    ),
    "polygon": ("polygon_position", "polygon_orientation", "polygon_type", "polygon_is_intersection"),
    "point": (
        "point_position",
        "point_orientation",
        "point_magnitude",
        "point_type",
        "point_side",
        "point_polygon",
    ),
    "edge": ("polygon_edge_index", "polygon_edge_type"),  # (2, E): concatenated along axis 1
}
_AGENT_FIELDS = FIELD_GROUPS["agent"]
_POLYGON_FIELDS = FIELD_GROUPS["polygon"]
_POINT_FIELDS = tuple(n for n in FIELD_GROUPS["point"] if n != "point_polygon")  # that one is offset


@dataclass
class Batch:
    """Scenes concatenated; ``*_batch`` vectors give each element's scene index (0..B-1).

    ``target``/``target_valid`` are cut to the requested horizon at collate time, so one cache serves
    every horizon of a sweep. ``focal_index`` holds indices into the concatenated agent axis.
    """

    scenario_ids: list[str]
    track_ids: list[list[str]]
    focal_index: torch.Tensor  # (B,) int64
    agent_batch: torch.Tensor  # (N,) int64
    polygon_batch: torch.Tensor  # (M,) int64
    point_polygon: torch.Tensor  # (P,) int64, global polygon index
    polygon_edge_index: torch.Tensor  # (2, E) int64, global polygon indices
    polygon_edge_type: torch.Tensor  # (E,) int64
    agent_position: torch.Tensor
    agent_heading: torch.Tensor
    agent_velocity: torch.Tensor
    agent_valid: torch.Tensor
    agent_type: torch.Tensor
    agent_category: torch.Tensor
    origin: torch.Tensor
    theta: torch.Tensor
    target: torch.Tensor  # (N, horizon, 2)
    target_valid: torch.Tensor  # (N, horizon)
    polygon_position: torch.Tensor
    polygon_orientation: torch.Tensor
    polygon_type: torch.Tensor
    polygon_is_intersection: torch.Tensor
    point_position: torch.Tensor
    point_orientation: torch.Tensor
    point_magnitude: torch.Tensor
    point_type: torch.Tensor
    point_side: torch.Tensor
    # the largest scene's agent and polygon counts, known at collate time (0: not known), so that
    # the graph builders size their padded blocks without reading a count back from the GPU
    max_agents: int = 0
    max_polygons: int = 0

    @property
    def num_scenes(self) -> int:
        return len(self.scenario_ids)

    @property
    def num_history(self) -> int:
        return int(self.agent_position.shape[1])

    @property
    def horizon(self) -> int:
        return int(self.target.shape[1])

    @classmethod
    def collate(cls, scenes: list[SceneFeatures], horizon: int | None = None) -> Batch:
        """Concatenate scenes; cut the future to ``horizon`` steps (default: all recorded)."""
        if not scenes:
            raise ValueError("cannot collate an empty list of scenes")
        recorded = min(s.num_future for s in scenes)
        horizon = recorded if horizon is None else horizon
        if horizon > recorded:
            raise ValueError(f"horizon {horizon} exceeds the recorded future of {recorded} steps")
        n_agents = [len(s.agent_type) for s in scenes]
        n_polygons = [len(s.polygon_type) for s in scenes]
        agent_offset = np.concatenate([[0], np.cumsum(n_agents)[:-1]])
        polygon_offset = np.concatenate([[0], np.cumsum(n_polygons)[:-1]])

        def cat(name: str) -> torch.Tensor:
            arrays = [getattr(s, name) for s in scenes]
            if name in ("target", "target_valid"):
                arrays = [a[:, :horizon] for a in arrays]
            return torch.from_numpy(np.concatenate(arrays, axis=0))

        out = {name: cat(name) for name in _AGENT_FIELDS + _POLYGON_FIELDS + _POINT_FIELDS}
        out["point_polygon"] = torch.from_numpy(
            np.concatenate([s.point_polygon + o for s, o in zip(scenes, polygon_offset)])
        )
        out["polygon_edge_index"] = torch.from_numpy(
            np.concatenate([s.polygon_edge_index + o for s, o in zip(scenes, polygon_offset)], axis=1)
        )
        out["polygon_edge_type"] = torch.from_numpy(np.concatenate([s.polygon_edge_type for s in scenes]))
        out["agent_batch"] = torch.from_numpy(np.repeat(np.arange(len(scenes)), n_agents))
        out["polygon_batch"] = torch.from_numpy(np.repeat(np.arange(len(scenes)), n_polygons))
        out["focal_index"] = torch.from_numpy(
            np.array([s.focal_index + o for s, o in zip(scenes, agent_offset)], dtype=np.int64)
        )
        return cls(
            scenario_ids=[s.scenario_id for s in scenes],
            track_ids=[s.track_ids for s in scenes],
            **out,
            max_agents=max(n_agents),
            max_polygons=max(n_polygons),
        )

    def group_bounds(self, src_max: int, dst_max: int, per_scene: int = 1) -> tuple[int, int, int] | None:
        """``radius_edges``' static ``bounds`` for groups that are scenes (``per_scene`` > 1: each
        scene's steps): (groups, largest source group, largest destination group); None when the
        batch does not know its scene sizes."""
        if not (self.max_agents and self.max_polygons):
            return None
        return self.num_scenes * per_scene, src_max, dst_max

    def pin_memory(self) -> Batch:
        """The batch with its tensors in page-locked memory (what ``DataLoader(pin_memory=True)``
        calls), so that ``to(cuda)`` copies them asynchronously."""
        pinned = {
            f.name: getattr(self, f.name).pin_memory()
            for f in fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return replace(self, **pinned)

    def to(self, device: torch.device | str) -> Batch:
        moved = {
            f.name: getattr(self, f.name).to(device, non_blocking=True)
            for f in fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return replace(self, **moved)
