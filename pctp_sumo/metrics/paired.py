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


def _pair_many(
    frames: Sequence[pd.DataFrame], value: str
) -> tuple[list[np.ndarray], np.ndarray, list[str], list[int]]:
    """``value`` of each frame on the (seed, scenario_id, track_id) rows all of them share with a
    finite value, in the seeds all have, kept only if present in every one of those seeds: a
    (seeds, rows) array per frame, each row's scene index, the scenes and the seeds."""
    keys = ["seed", *PAIR_KEYS]
    cols = [f"v{i}" for i in range(len(frames))]
    m = frames[0][[*keys, value]].rename(columns={value: cols[0]})
    for col, f in zip(cols[1:], frames[1:]):
        m = m.merge(f[[*keys, value]].rename(columns={value: col}), on=keys, validate="one_to_one")
    m = m[np.isfinite(m[cols].to_numpy(float)).all(axis=1)]
    seeds = sorted(set.intersection(*(set(f["seed"]) for f in frames)) & set(m["seed"]))
    m = m[m["seed"].isin(seeds)]
    per_row = m.groupby(list(PAIR_KEYS))["seed"].nunique()
    complete = per_row[per_row == len(seeds)].index
    m = m.set_index(list(PAIR_KEYS)).loc[complete].reset_index().sort_values(keys)
    n_rows = len(complete)
    values = [m[c].to_numpy(float).reshape(len(seeds), n_rows) for c in cols]
    first = m[m["seed"] == seeds[0]] if seeds else m
    codes, scenes = pd.factorize(first["scenario_id"], sort=True)
    return values, np.asarray(codes), [str(s) for s in scenes], [int(s) for s in seeds]


def pair_rows(a: pd.DataFrame, b: pd.DataFrame, value: str) -> PairedRows:
    """``a`` and ``b``: one row per (seed, scenario_id, track_id) with the column ``value``. Rows are
    kept where both have a finite value, in the seeds both have, and only if present in every one of
    those seeds (so the same agents count in each seed)."""
    (va, vb), codes, scenes, seeds = _pair_many([a, b], value)
    return PairedRows(va, vb, codes, scenes, seeds)


def _replicate_totals(
    values: Sequence[np.ndarray], scene: np.ndarray, n_scenes: int, n_boot: int, seed: int
) -> tuple[list[np.ndarray], np.ndarray]:
    """Two-way bootstrap: per replicate, the total of each (seeds, rows) array over the drawn seeds and
    scenes (the same draws for every array), and the replicate's row count."""
    n_seeds = values[0].shape[0]
    count = np.bincount(scene, minlength=n_scenes).astype(float)
    rng = np.random.default_rng(seed)
    seed_w = np.stack(
        [np.bincount(rng.integers(0, n_seeds, n_seeds), minlength=n_seeds) for _ in range(n_boot)]
    )
    scene_w = np.stack(
        [np.bincount(rng.integers(0, n_scenes, n_scenes), minlength=n_scenes) for _ in range(n_boot)]
    ).astype(float)
    totals = []
    for v in values:
        # per (seed, scene) sums; replicate r: sum over s, c of seed_w[r,s] * scene_w[r,c] * sums[s,c]
        sums = np.stack([np.bincount(scene, weights=v[s], minlength=n_scenes) for s in range(n_seeds)])
        totals.append(np.einsum("rs,sc,rc->r", seed_w, sums, scene_w))
    return totals, seed_w.sum(1) * (scene_w @ count)


def _pct(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """100 (a − b) / b, NaN where b is 0 (e.g. a miss rate of 0: no %)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0, 100.0 * (a - b) / b, np.nan)


def _interval(x: np.ndarray, level: float) -> tuple[float, float]:
    if not np.isfinite(x).any():
        return float("nan"), float("nan")
    lo, hi = np.nanpercentile(x, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def bootstrap_paired(
    pairs: PairedRows, n_boot: int = 2000, seed: int = 0, level: float = 0.95
) -> PairedDifference:
    """The mean difference ``a − b`` and its percentile CI from ``n_boot`` two-way replicates."""
    n_seeds, n_rows = pairs.a.shape
    if n_seeds == 0 or n_rows == 0:
        nan = float("nan")
        return PairedDifference(nan, nan, nan, nan, nan, nan, nan, nan, 0, 0, n_seeds)
    n_scenes = len(pairs.scenes)
    (tot_a, tot_b), n = _replicate_totals([pairs.a, pairs.b], pairs.scene, n_scenes, n_boot, seed)
    lo, hi = _interval((tot_a - tot_b) / n, level)
    plo, phi = _interval(_pct(tot_a, tot_b), level)
    mean_a, mean_b = float(pairs.a.mean()), float(pairs.b.mean())
    return PairedDifference(
        mean_a, mean_b, mean_a - mean_b, lo, hi, float(_pct(mean_a, mean_b)), plo, phi,
        n_rows, n_scenes, n_seeds,
    )  # fmt: skip


@dataclass(frozen=True)
class GapChange:
    """How the relative difference a − b (% of b) moves from a ``near`` setting to a ``far`` one (e.g.
    a short and a long horizon) on the same agents and seeds: ``change = far_pct − near_pct`` in
    percentage points, with its bootstrap CI."""

    near_pct: float
    far_pct: float
    change: float
    ci_low: float
    ci_high: float
    rows: int
    scenes: int
    seeds: int

    @property
    def excludes_zero(self) -> bool:
        return self.ci_low > 0 or self.ci_high < 0


def bootstrap_gap_change(
    near_a: pd.DataFrame,
    near_b: pd.DataFrame,
    far_a: pd.DataFrame,
    far_b: pd.DataFrame,
    value: str,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> GapChange:
    """``far_pct − near_pct`` of ``value`` on the rows all four frames share, with a percentile CI from
    two-way replicates that draw the same scenes and seeds for both settings: the two gaps are
    measured on the same agents, so their difference is far tighter than two separate CIs suggest."""
    vals, scene, scenes, seeds = _pair_many([near_a, near_b, far_a, far_b], value)
    n_rows = vals[0].shape[1]
    if not seeds or n_rows == 0:
        nan = float("nan")
        return GapChange(nan, nan, nan, nan, nan, 0, 0, len(seeds))
    tots, _ = _replicate_totals(vals, scene, len(scenes), n_boot, seed)
    lo, hi = _interval(_pct(tots[2], tots[3]) - _pct(tots[0], tots[1]), level)
    near, far = (float(_pct(vals[i].mean(), vals[i + 1].mean())) for i in (0, 2))
    return GapChange(near, far, far - near, lo, hi, n_rows, len(scenes), len(seeds))


def paired_differences(
    a: pd.DataFrame, b: pd.DataFrame, metrics: Sequence[str], n_boot: int = 2000, seed: int = 0
) -> dict[str, PairedDifference]:
    """``bootstrap_paired`` of every metric column in ``metrics`` (each paired on its own finite rows)."""
    return {m: bootstrap_paired(pair_rows(a, b, m), n_boot=n_boot, seed=seed) for m in metrics}
