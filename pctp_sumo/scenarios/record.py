"""The contract between simulation and scenario cutting: one recorded run as flat per-state arrays.

The simulation side (``pctp_sumo.sim.runner``) fills it; the scenario side (``windows``) cuts it into
AV2 scenarios. Neither side imports the other's internals, only this record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pctp_sumo.scenarios.types import ObjectType


@dataclass
class RunRecord:
    """All states of one run after warm-up, in AV2 conventions, rows sorted by (object, step).

    ``step`` counts 0.1 s steps from the end of the warm-up (step 0 is simulation time
    ``first_step_ns``); ``obj`` indexes the object tables. Positions are box centres (metres, network
    frame), headings radians CCW from +x, velocities m/s vectors. Lane changes come from SUMO's own
    lane-change output: object, step and direction (+1 left, -1 right).
    """

    step: np.ndarray  # (N,) int64
    obj: np.ndarray  # (N,) int64
    position: np.ndarray  # (N, 2) float64
    heading: np.ndarray  # (N,) float64
    velocity: np.ndarray  # (N, 2) float64
    speed: np.ndarray  # (N,) float64
    object_ids: list[str]  # SUMO id (+ "#k" after the k-th teleport)
    object_types: list[ObjectType]
    object_vclass: list[str]
    num_steps: int
    first_step_ns: int
    lc_obj: np.ndarray  # (C,) int64
    lc_step: np.ndarray  # (C,) int64
    lc_dir: np.ndarray  # (C,) int64
