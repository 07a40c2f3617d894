"""The budget sections' figures (matplotlib, Agg, PNG): the paired gap against the budget with both
intervals, and the learning curves of the cool-down branches."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.sweep.plots import _save, plt

CURVE_METRIC = "val_brier_minFDE_6"


def gain_vs_budget(gaps: pd.DataFrame, path: Path, intervals: dict[str, tuple[str, str]]) -> Path:
    """A panel per horizon: PCTP − QCNet-style (%) against the budget (log 2 axis), each interval as
    error bars side by side."""
    horizons = sorted(set(gaps["horizon_s"]))
    fig, axes = plt.subplots(1, len(horizons), figsize=(4.4 * len(horizons), 3.6), squeeze=False)
    for ax, h in zip(axes.flat, horizons):
        g = gaps[gaps["horizon_s"] == h].sort_values("budget")
        x = g["budget"].to_numpy(float)
        for i, (name, (lo, hi)) in enumerate(intervals.items()):
            shift = x * (1.06 if i else 1 / 1.06)
            err = np.vstack([g["pct"] - g[lo], g[hi] - g["pct"]])
            ax.errorbar(shift, g["pct"], yerr=err, fmt="o-" if i == 0 else "s--", capsize=3, lw=1, label=name)
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_xscale("log", base=2)
        ax.set_title(f"{h:g} s", fontsize=9)
        ax.set_xlabel("budget (optimizer steps)")
        ax.set_ylabel("PCTP − QCNet-style (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("PCTP's paired gap against the training budget, 95 % intervals (negative = PCTP better)")
    fig.tight_layout()
    return _save(fig, path)


def budget_curves(items: Sequence[Any], results: dict[str, Any], path: Path) -> Path:
    """A panel per horizon: val brier-minFDE₆ against steps, mean over seeds per method; the trunk
    and the longest branch as one line, each shorter branch's cool-down as a thin line from its
    branch point."""
    curves: dict[tuple[float, str, int], list[list[tuple[int, float]]]] = {}
    for it in items:
        res = results.get(it.cell.key)
        if res is None:
            continue
        curve = [(int(p["step"]), float(p[CURVE_METRIC])) for p in res.val_curve if p.get(CURVE_METRIC)]
        curves.setdefault((it.cell.horizon / STEP_HZ, it.label, it.cell.budget), []).append(curve)
    horizons = sorted({h for h, _, _ in curves})
    fig, axes = plt.subplots(
        1, max(len(horizons), 1), figsize=(4.4 * max(len(horizons), 1), 3.6), squeeze=False
    )
    for ax, h in zip(axes.flat, horizons):
        labels = list(dict.fromkeys(lb for hh, lb, _ in curves if hh == h))
        for i, label in enumerate(labels):
            budgets = sorted(b for hh, lb, b in curves if hh == h and lb == label)
            for b in budgets:
                mean = _mean_curve(curves[(h, label, b)])
                if b != budgets[-1]:
                    mean = {s: v for s, v in mean.items() if s >= b}
                longest = b == budgets[-1]
                if mean:
                    style = {"lw": 1.4, "marker": ".", "label": label} if longest else {"lw": 0.8}
                    ax.plot(list(mean), list(mean.values()), color=f"C{i}", **style)
        ax.set_xscale("log", base=2)
        ax.set_title(f"{h:g} s", fontsize=9)
        ax.set_xlabel("optimizer step")
        ax.set_ylabel("val brier-minFDE$_6$ (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Learning curves: the constant phase and each cool-down branch, mean over seeds")
    fig.tight_layout()
    return _save(fig, path)


def _mean_curve(curves: list[list[tuple[int, float]]]) -> dict[int, float]:
    """Mean over seeds at the steps every seed has."""
    steps = set.intersection(*({s for s, _ in c} for c in curves)) if curves else set()
    by = [dict(c) for c in curves]
    return {s: float(np.mean([c[s] for c in by])) for s in sorted(steps)}
