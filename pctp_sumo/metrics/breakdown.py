"""Metric tables broken down by horizon cut, focal behaviour and object type.

One long table serves the terminal, the CSV/Parquet file and the sweep report: one row per
(breakdown, group, horizon cut) with the row count and every ``<metric>_<K>`` column of
``pctp_sumo.metrics.av2``. ``breakdown`` is ``"all"`` (group ``"all"``) or the name of a
grouping (``"behaviour"``, ``"object_type"``); every group is scored at every cut, re-selecting the
best mode at each cut.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.metrics.av2 import DEFAULT_KS, METRIC_NAMES, MISS_THRESHOLD_M, row_metrics_by_horizon

KEY_COLUMNS = ("breakdown", "group", "horizon_steps", "horizon_s", "count")


def metric_columns(ks: Sequence[int] = DEFAULT_KS) -> list[str]:
    """``minADE_6, minFDE_6, …, minADE_1, …`` in the order the tables show them."""
    return [f"{m}_{k}" for k in sorted(ks, reverse=True) for m in METRIC_NAMES]


def breakdown_table(
    pred: Any,
    prob: Any,
    gt: Any,
    valid: Any | None = None,
    groups: Mapping[str, Sequence[str]] | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    cuts: Sequence[int] | None = None,
    miss_threshold: float = MISS_THRESHOLD_M,
    step_hz: int = STEP_HZ,
) -> pd.DataFrame:
    """The long metric table (see the module docstring).

    Args:
        pred, prob, gt, valid: as in ``metrics.compute_metrics`` (S rows).
        groups: breakdown name → one label per row, e.g. ``{"behaviour": [...], "object_type": [...]}``.
        cuts: horizon cuts in steps (default: every second up to the horizon, and the horizon).
    """
    by_cut = row_metrics_by_horizon(pred, prob, gt, valid, ks, cuts, miss_threshold)
    n = len(next(iter(next(iter(by_cut.values())).values())).scored)
    selections: list[tuple[str, str, np.ndarray]] = [("all", "all", np.ones(n, dtype=bool))]
    for name, labels in (groups or {}).items():
        labels = np.asarray([str(x) for x in labels], dtype=object)
        if len(labels) != n:
            raise ValueError(f"breakdown {name!r} has {len(labels)} labels for {n} rows")
        selections += [(name, str(g), labels == g) for g in sorted(set(labels.tolist()))]
    records = []
    for cut, per_k in by_cut.items():
        for name, group, mask in selections:
            record: dict[str, Any] = {
                "breakdown": name,
                "group": group,
                "horizon_steps": cut,
                "horizon_s": cut / step_hz,
                "count": int((mask & next(iter(per_k.values())).scored).sum()),
            }
            for rows in per_k.values():
                record.update(rows.mean(mask))
            records.append(record)
    return pd.DataFrame.from_records(records, columns=[*KEY_COLUMNS, *metric_columns(ks)])


def format_table(df: pd.DataFrame, columns: Sequence[str], title: str | None = None) -> str:
    """A fixed-width text table of ``columns`` (floats with 3 decimals, NaN as ``-``)."""

    def cell(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return "-" if math.isnan(v) else f"{v:.3f}"
        return str(v)

    body = [[cell(v) for v in row] for row in df[list(columns)].itertuples(index=False)]
    widths = [max(len(c), *(len(r[i]) for r in body)) if body else len(c) for i, c in enumerate(columns)]
    lines = [title] if title else []
    lines.append("  ".join(c.rjust(w) for c, w in zip(columns, widths)))
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in body]
    return "\n".join(lines)


def terminal_summary(df: pd.DataFrame, ks: Sequence[int] = DEFAULT_KS) -> str:
    """What ``pctp-sumo eval`` prints: the all-rows metrics at every cut, then each breakdown at the
    full horizon."""
    shown = [c for c in metric_columns(ks) if not c.startswith("minADE_any")]
    full = df["horizon_steps"].max()
    df = df.assign(horizon_s=[f"{h:g}" for h in df["horizon_s"]])
    parts = [
        format_table(
            df[df["breakdown"] == "all"],
            ["horizon_s", "count", *shown],
            "by horizon cut (best mode re-selected)",
        )
    ]
    for name in dict.fromkeys(df["breakdown"]):
        if name == "all":
            continue
        sub = df[(df["breakdown"] == name) & (df["horizon_steps"] == full)]
        parts.append(format_table(sub, ["group", "count", *shown], f"by {name} at {full / STEP_HZ:g} s"))
    return "\n\n".join(parts)
