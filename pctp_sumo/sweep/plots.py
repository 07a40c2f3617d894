"""The sweep report's figures (matplotlib, Agg backend, PNG). Inputs are the report's summary tables
(``report.summarise``): one row per (family, label, horizon) with ``<metric>_mean``/``_std`` columns."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from pctp_sumo.constants import HEADLINE_METRICS
from pctp_sumo.fileio import atomic_path  # noqa: E402

MAIN_METRICS = HEADLINE_METRICS
LABELS = {
    "minADE_6": "minADE$_6$ (m)",
    "minFDE_6": "minFDE$_6$ (m)",
    "brier_minFDE_6": "brier-minFDE$_6$ (m)",
    "MR_6": "MR$_6$",
    "minFDE_1": "minFDE$_1$ (m)",
}


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        with atomic_path(path, keep_suffix=True) as tmp:
            fig.savefig(tmp, dpi=110, bbox_inches="tight", metadata={"Software": None})
    finally:
        plt.close(fig)
    return path


def metric_vs_horizon(summary: pd.DataFrame, path: Path, metrics: Sequence[str] = MAIN_METRICS) -> Path:
    """One panel per metric: mean ± std over seeds against the trained horizon, a line per method."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    for ax, m in zip(np.atleast_1d(axes), metrics):
        for label, g in summary.groupby("label", sort=False):
            g = g.sort_values("horizon_s")
            ax.errorbar(
                g["horizon_s"], g[f"{m}_mean"], yerr=g[f"{m}_std"], marker="o", capsize=3, label=label
            )
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel(LABELS.get(m, m))
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.suptitle("Metric against prediction horizon (mean ± std over seeds)")
    return _save(fig, path)


def gain_vs_horizon(gains: pd.DataFrame, path: Path, metrics: Sequence[str] = MAIN_METRICS) -> Path:
    """Relative gain (%) of PCTP over each baseline against the horizon; positive = PCTP better."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    for ax, m in zip(np.atleast_1d(axes), metrics):
        for base, g in gains.groupby("baseline", sort=False):
            g = g.sort_values("horizon_s")
            ax.errorbar(g["horizon_s"], g[f"{m}_mean"], yerr=g[f"{m}_std"], marker="o", capsize=3, label=base)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel(f"gain in {LABELS.get(m, m).replace(' (m)', '')} (%)")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8, title="PCTP vs")
    fig.suptitle("Relative gain of PCTP over each baseline (positive = PCTP lower error)")
    return _save(fig, path)


def grouped_bars(
    summary: pd.DataFrame, path: Path, title: str, metrics: Sequence[str] = MAIN_METRICS
) -> Path:
    """Bars per label, grouped by horizon (schedule or switch ablations), with std error bars."""
    labels = list(dict.fromkeys(summary["label"]))
    horizons = sorted(set(summary["horizon_s"]))
    width = 0.8 / max(len(labels), 1)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.6))
    for ax, m in zip(np.atleast_1d(axes), metrics):
        for i, label in enumerate(labels):
            g = summary[summary["label"] == label].set_index("horizon_s").reindex(horizons)
            x = np.arange(len(horizons)) + (i - (len(labels) - 1) / 2) * width
            ax.bar(x, g[f"{m}_mean"], width, yerr=g[f"{m}_std"], capsize=2, label=label)
        ax.set_xticks(np.arange(len(horizons)), [f"{h:g} s" for h in horizons])
        ax.set_ylabel(LABELS.get(m, m))
        ax.grid(alpha=0.3, axis="y")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def metric_vs_cut(cuts: pd.DataFrame, path: Path, metric: str = "minFDE_6") -> Path:
    """Within the longest trained horizon: the metric at each cut (best mode re-selected), per method."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for label, g in cuts.groupby("label", sort=False):
        g = g.sort_values("cut_s")
        ax.errorbar(
            g["cut_s"], g[f"{metric}_mean"], yerr=g[f"{metric}_std"], marker=".", capsize=2, label=label
        )
    ax.set_xlabel("horizon cut (s)")
    ax.set_ylabel(LABELS.get(metric, metric))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{LABELS.get(metric, metric)} at each cut of the {cuts['horizon_s'].max():g} s models")
    return _save(fig, path)


def paired_gain_vs_horizon(table: pd.DataFrame, path: Path, metrics: Sequence[str] = MAIN_METRICS) -> Path:
    """PCTP − each baseline (A − B in % of B; negative = PCTP lower error, the report's one sign
    convention) against the horizon, with the interval the reading uses (the wider of the
    run-clustered and seed-level ones, columns ``pct_read_*``) as error bars; solid: focal agents,
    dashed: all scored."""
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.0 * len(metrics), 3.8))
    for ax, m in zip(np.atleast_1d(axes), metrics):
        sub = table[table["metric"] == m]
        for (base, subset), g in sub.groupby(["b", "subset"], sort=False):
            g = g.sort_values("horizon_s")
            gain, lo, hi = g["pct"], g["pct_read_low"], g["pct_read_high"]
            shift = 0.08 if subset == "focal" else -0.08  # side by side, not on top of each other
            ax.errorbar(
                g["horizon_s"] + shift,
                gain,
                yerr=[gain - lo, hi - gain],
                marker="o",
                capsize=3,
                ls="-" if subset == "focal" else "--",
                label=f"vs {base} ({subset})",
            )
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("horizon (s)")
        ax.set_ylabel(f"PCTP − B in {LABELS.get(m, m).replace(' (m)', '')} (% of B)")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    fig.suptitle(
        "PCTP − each baseline, paired, with the wider of the run-clustered and seed-level 95 % "
        "intervals (negative = PCTP better)"
    )
    fig.tight_layout()
    return _save(fig, path)


def learning_curves(items: Sequence, results: dict, path: Path, metric: str) -> Path:
    """Val ``metric`` against optimizer steps: a panel per horizon for the methods family (colour per
    method, a line per seed) and one panel per horizon of the schedule and ablation cells."""
    panels: dict[str, dict[str, list]] = {}
    for it in items:
        res = results.get(it.cell.key)
        if res is None or not res.val_curve:
            continue
        family = "methods" if it.family == "methods" else "schedules / ablations"
        title = f"{family}, {it.cell.horizon / 10:g} s"
        curve = [(p["step"], p[metric]) for p in res.val_curve if p.get(metric) is not None]
        if not curve or curve[-1][0] == 0:  # an untrained method (constant velocity): no curve
            continue
        panels.setdefault(title, {}).setdefault(it.label, [])
        if it.cell.key not in {k for k, _ in panels[title][it.label]}:
            panels[title][it.label].append((it.cell.key, curve))
    n = max(len(panels), 1)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (title, by_label) in zip(axes.flat, panels.items()):
        for i, (label, curves) in enumerate(by_label.items()):
            colour = f"C{i % 10}"
            for j, (_, curve) in enumerate(curves):
                if curve:
                    x, y = zip(*curve)
                    ax.plot(x, y, color=colour, marker=".", lw=1, label=label if j == 0 else None)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("optimizer step")
        ax.set_ylabel("val brier-minFDE$_6$ (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle("Learning curves: val brier-minFDE$_6$, one line per seed")
    fig.tight_layout()
    return _save(fig, path)
