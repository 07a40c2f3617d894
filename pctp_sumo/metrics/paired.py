"""Paired comparison of two methods scored on the same agents: the mean per-agent difference of a
metric with a bootstrap confidence interval over scenes and seeds.

Two methods are compared only on the (seed, scenario, track) rows both have, so they are scored on
identical agents and training seeds. The bootstrap is two-way: each replicate draws seeds and scenes
with replacement, independently, and keeps every agent of a drawn scene (agents of one scene are not
independent, so the scene is the resampling unit). The interval is the percentile interval of the
replicates' mean difference; the relative difference is that mean over the baseline's mean on the
same draw, in percent.

Sign convention: ``a − b``; for error metrics (lower is better) a negative difference means ``a`` is
better.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

PAIR_KEYS = ("scenario_id", "track_id")


@dataclass(frozen=True)
class PairedRows:
    """Two methods' values on the rows they share: ``a`` and ``b`` are (seeds, rows); ``scene`` (rows,)
    indexes ``scenes``, the scenario of each row (the same row set in every seed)."""

    a: np.ndarray
    b: np.ndarray
    scene: np.ndarray
    scenes: list[str]
    seeds: list[int]


@dataclass(frozen=True)
class PairedDifference:
    """Mean of ``a − b`` over the paired rows, with its bootstrap CI; ``pct*`` relative to b's mean.
    Units are the metric's (metres for the displacement metrics, a rate for MR)."""

    mean_a: float
    mean_b: float
    diff: float
    ci_low: float
    ci_high: float
    pct: float
    pct_low: float
    pct_high: float
    rows: int  # paired rows per seed
    scenes: int
    seeds: int

    @property
    def excludes_zero(self) -> bool:
        return self.ci_low > 0 or self.ci_high < 0


def pair_rows(a: pd.DataFrame, b: pd.DataFrame, value: str) -> PairedRows:
    """``a`` and ``b``: one row per (seed, scenario_id, track_id) with the column ``value``. Rows are
    kept where both have a finite value, in the seeds both have, and only if present in every one of
    those seeds (so the same agents count in each seed)."""
    keys = ["seed", *PAIR_KEYS]
    m = a[[*keys, value]].merge(b[[*keys, value]], on=keys, suffixes=("_a", "_b"), validate="one_to_one")
    m = m[np.isfinite(m[f"{value}_a"]) & np.isfinite(m[f"{value}_b"])]
    seeds = sorted(set(a["seed"]) & set(b["seed"]) & set(m["seed"]))
    m = m[m["seed"].isin(seeds)]
    per_row = m.groupby(list(PAIR_KEYS))["seed"].nunique()
    complete = per_row[per_row == len(seeds)].index
    m = m.set_index(list(PAIR_KEYS)).loc[complete].reset_index().sort_values(keys)
    n_rows = len(complete)
    va = m[f"{value}_a"].to_numpy(float).reshape(len(seeds), n_rows)
    vb = m[f"{value}_b"].to_numpy(float).reshape(len(seeds), n_rows)
    first = m[m["seed"] == seeds[0]] if seeds else m
    codes, scenes = pd.factorize(first["scenario_id"], sort=True)
    return PairedRows(va, vb, np.asarray(codes), [str(s) for s in scenes], [int(s) for s in seeds])


def bootstrap_paired(
    pairs: PairedRows, n_boot: int = 2000, seed: int = 0, level: float = 0.95
) -> PairedDifference:
    """The mean difference ``a − b`` and its percentile CI from ``n_boot`` two-way replicates."""
    n_seeds, n_rows = pairs.a.shape
    if n_seeds == 0 or n_rows == 0:
        nan = float("nan")
        return PairedDifference(nan, nan, nan, nan, nan, nan, nan, nan, 0, 0, n_seeds)
    n_scenes = len(pairs.scenes)
    # per (seed, scene) sums, and agents per scene: a replicate's mean is a weighted sum of these
    sum_a = np.zeros((n_seeds, n_scenes))
    sum_b = np.zeros((n_seeds, n_scenes))
    for s in range(n_seeds):
        sum_a[s] = np.bincount(pairs.scene, weights=pairs.a[s], minlength=n_scenes)
        sum_b[s] = np.bincount(pairs.scene, weights=pairs.b[s], minlength=n_scenes)
    count = np.bincount(pairs.scene, minlength=n_scenes).astype(float)
    rng = np.random.default_rng(seed)
    seed_w = np.stack(
        [np.bincount(rng.integers(0, n_seeds, n_seeds), minlength=n_seeds) for _ in range(n_boot)]
    )
    scene_w = np.stack(
        [np.bincount(rng.integers(0, n_scenes, n_scenes), minlength=n_scenes) for _ in range(n_boot)]
    ).astype(float)
    # replicate r: sum over seeds s and scenes c of seed_w[r,s] * scene_w[r,c] * sum[s,c]
    tot_a = np.einsum("rs,sc,rc->r", seed_w, sum_a, scene_w)
    tot_b = np.einsum("rs,sc,rc->r", seed_w, sum_b, scene_w)
    n = seed_w.sum(1) * (scene_w @ count)
    diff = (tot_a - tot_b) / n
    with np.errstate(divide="ignore", invalid="ignore"):  # a baseline mean of 0 (e.g. MR): no %
        pct = np.where(tot_b != 0, 100.0 * (tot_a - tot_b) / tot_b, np.nan)
    q = [50 * (1 - level), 50 * (1 + level)]
    lo, hi = np.percentile(diff, q)
    plo, phi = np.nanpercentile(pct, q) if np.isfinite(pct).any() else (np.nan, np.nan)
    mean_a, mean_b = float(pairs.a.mean()), float(pairs.b.mean())
    return PairedDifference(
        mean_a,
        mean_b,
        mean_a - mean_b,
        float(lo),
        float(hi),
        100.0 * (mean_a - mean_b) / mean_b if mean_b != 0 else float("nan"),
        float(plo),
        float(phi),
        n_rows,
        n_scenes,
        n_seeds,
    )


def paired_differences(
    a: pd.DataFrame, b: pd.DataFrame, metrics: Sequence[str], n_boot: int = 2000, seed: int = 0
) -> dict[str, PairedDifference]:
    """``bootstrap_paired`` of every metric column in ``metrics`` (each paired on its own finite rows)."""
    return {m: bootstrap_paired(pair_rows(a, b, m), n_boot=n_boot, seed=seed) for m in metrics}
