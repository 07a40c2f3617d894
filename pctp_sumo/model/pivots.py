"""Pivot indexing: the one place that maps (horizon, pivot schedule) to future indices.

A schedule lists the pivot count of each level, coarse to fine, e.g. ``(1, 2, 6)`` for a 60-step
future. Level ``l`` has interval ``Δ_l = F / P_l`` steps and its pivots sit at the 0-indexed future
indices ``Δ_l − 1, 2Δ_l − 1, …, F − 1`` (paper eq. 4; the reference code's slicing).

Pivot-guided decoding splits the future into the finest level's ``P_L`` segments of ``Δ_L`` steps;
segment ``j`` (future indices ``jΔ_L … (j+1)Δ_L − 1``) is governed by pivot ``j − 1`` of the finest
level, and segment 0 by the origin (the agent's position at the last observed step), written ``-1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from pctp_sumo.errors import PctpError


@dataclass(frozen=True)
class PivotLayout:
    """Where each level's pivots fall in a ``horizon``-step future, and which pivot governs each step."""

    horizon: int
    schedule: tuple[int, ...]

    @property
    def num_levels(self) -> int:
        return len(self.schedule)

    @property
    def intervals(self) -> tuple[int, ...]:
        """Δ_l in steps per level."""
        return tuple(self.horizon // p for p in self.schedule)

    def level_indices(self, level: int) -> tuple[int, ...]:
        """0-indexed future indices of level ``level``'s pivots (``-1`` is the finest level)."""
        delta = self.intervals[level]
        return tuple(range(delta - 1, self.horizon, delta))

    @property
    def segment_length(self) -> int:
        return self.intervals[-1]

    @property
    def anchors(self) -> tuple[int, ...]:
        """For each future step, the finest-level pivot that governs it (``-1`` = the origin)."""
        return tuple(t // self.segment_length - 1 for t in range(self.horizon))

    def index_tensor(self, level: int, device: torch.device | str | None = None) -> torch.Tensor:
        return torch.tensor(self.level_indices(level), dtype=torch.long, device=device)


def pivot_layout(horizon: int, schedule: tuple[int, ...] | list[int]) -> PivotLayout:
    """Validate ``schedule`` against ``horizon``; a count that does not divide it raises PctpError."""
    schedule = tuple(int(p) for p in schedule)
    if horizon < 1:
        raise PctpError(f"horizon must be at least 1 step, got {horizon}")
    if not schedule:
        raise PctpError("pivot_schedule is empty; give at least one level, e.g. [1, 2, 6]")
    for p in schedule:
        if p < 1 or horizon % p:
            raise PctpError(
                f"pivot_schedule {list(schedule)}: {p} pivots do not divide the horizon of {horizon} steps "
                f"(each level's count must be a divisor of {horizon})"
            )
    if any(b < a for a, b in zip(schedule, schedule[1:])):
        raise PctpError(f"pivot_schedule {list(schedule)} must be coarse to fine (non-decreasing counts)")
    return PivotLayout(horizon=horizon, schedule=schedule)


def _divisors(n: int) -> list[int]:
    return [d for d in range(1, n + 1) if n % d == 0]


def scale_schedule(
    schedule: tuple[int, ...] | list[int],
    from_horizon: int,
    to_horizon: int,
    keep: Literal["interval", "count"] = "count",
) -> tuple[int, ...]:
    """The schedule to use at ``to_horizon`` for one given at ``from_horizon`` (horizon sweeps).

    ``keep="count"`` (default) keeps each level's count, so intervals scale with the horizon as in
    the paper's T_f, T_f/2, … definition and every horizon gets the same levels; a count that does not
    divide ``to_horizon`` is refused (PctpError), never snapped, so a sweep cannot silently compare
    different architectures. ``keep="interval"`` keeps each level's interval in steps (counts scale
    with the horizon, so a pivot every 1 s stays a pivot every 1 s; a level with a single pivot stays
    the goal pivot); each count is snapped to the nearest divisor of ``to_horizon`` (ties to the
    smaller), kept non-decreasing, and repeated levels are merged.
    """
    pivot_layout(from_horizon, tuple(schedule))
    if to_horizon < 1:
        raise PctpError(f"horizon must be at least 1 step, got {to_horizon}")
    if keep == "count":
        bad = [p for p in schedule if to_horizon % p]
        if bad:
            raise PctpError(
                f"pivot_schedule {list(schedule)} cannot keep its counts at {to_horizon} steps "
                f"({to_horizon / 10:g} s): {bad[0]} pivots do not divide {to_horizon} steps "
                "(choose counts that divide every horizon, or schedule_scaling = 'interval')"
            )
        return tuple(int(p) for p in schedule)
    divisors = _divisors(to_horizon)
    out: list[int] = []
    for p in schedule:
        want = p if p == 1 else p * to_horizon / from_horizon
        best = min(divisors, key=lambda d: (abs(d - want), d))
        if out and best < out[-1]:
            best = out[-1]
        if not out or best != out[-1]:
            out.append(best)
    return tuple(out)
