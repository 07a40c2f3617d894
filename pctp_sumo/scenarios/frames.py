"""SUMO → AV2 conventions, in one place.

SUMO reports an object's position as the **centre of its front bumper** (vehicles; persons in the
striping model likewise: their lane position is their front) and its angle in **degrees clockwise from
north** (navigational). AV2 wants the **centre of the box** in metres, the heading in **radians
counter-clockwise from +x**, wrapped to [-π, π), and the velocity as a map-frame vector in m/s.
"""

from __future__ import annotations

import numpy as np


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
    """Per-state arrays (N,2), (N,), (N,), (N,) from SUMO → (box centre (N,2), heading (N,), velocity (N,2)).

    ``length`` is each state's object length in metres; the centre lies half of it behind the front.
    """
    heading = sumo_angle_to_heading(angle_deg)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    centre = (
        np.asarray(front_xy, dtype=np.float64)
        - (0.5 * np.asarray(length, dtype=np.float64))[:, None] * direction
    )
    velocity = np.asarray(speed, dtype=np.float64)[:, None] * direction
    return centre, heading, velocity
