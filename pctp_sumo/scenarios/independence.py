"""How independent a split's scenarios are, from the manifest: the simulation runs they come from,
the windows, the largest share of scenarios from one run, and whether windows of one run overlap.

The scenes of one run share its traffic, and the focal agents of one window share every input, so a
split's effective size is nearer its number of runs than its number of scenes.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd


@dataclass(frozen=True)
class SplitIndependence:
    """One split's independence figures (counts; ``largest_run_share`` a fraction of its scenes;
    ``min_window_gap`` the smallest step between two window starts of one run, None if no run has
    two windows; ``window_steps`` history + future)."""

    split: str
    scenes: int
    runs: int
    windows: int
    largest_run_share: float
    min_window_gap: int | None
    window_steps: int

    @property
    def overlapping(self) -> bool:
        return self.min_window_gap is not None and self.min_window_gap < self.window_steps


def split_independence(manifest: pd.DataFrame) -> list[SplitIndependence]:
    """The figures of every split in ``manifest`` (columns split, run_id, window_start, history,
    future), in the order the splits first appear."""
    out = []
    for split, m in manifest.groupby("split", sort=False):
        per_run = m.groupby("run_id").size()
        starts = m[["run_id", "window_start"]].drop_duplicates().sort_values(["run_id", "window_start"])
        gaps = starts.groupby("run_id")["window_start"].diff().dropna()
        out.append(
            SplitIndependence(
                split=str(split),
                scenes=len(m),
                runs=len(per_run),
                windows=len(starts),
                largest_run_share=float(per_run.max() / len(m)),
                min_window_gap=int(gaps.min()) if len(gaps) else None,
                window_steps=int((m["history"] + m["future"]).max()),
            )
        )
    return out


def independence_lines(rows: list[SplitIndependence]) -> list[str]:
    """A markdown table of ``rows``."""
    lines = [
        "| split | scenes | runs | windows | scenes per run | largest share of one run | windows overlap |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        overlap = "yes" if r.overlapping else "no"
        gap = "–" if r.min_window_gap is None else f"{overlap} (stride >= {r.min_window_gap})"
        lines.append(
            f"| {r.split} | {r.scenes} | {r.runs} | {r.windows} | {r.scenes / r.runs:.1f} | "
            f"{100 * r.largest_run_share:.1f} % | {gap} |"
        )
    return lines
