"""Paired comparison of two methods scored on the same agents: the mean per-agent difference of a
metric, with a bootstrap interval clustered by simulation run and a seed-level t-interval beside it.

Two methods are compared only on the (seed, scenario, track) rows both have, so they are scored on
identical agents and training seeds. Where the rows say which simulation run and window each scene
was cut from (``run_id``, ``window_start``), the rows are first reduced to one per (run, window,
track): the focal siblings of one window share their inputs, so an agent scored in several of them is
one observation, not several. Two intervals are then computed:

- **run-clustered bootstrap**: each replicate draws seeds and simulation runs with replacement,
  independently (crossed), the same draws for both methods, and keeps every row of a drawn run (the
  scenes of one run share its traffic, so the run is the unit of independence). Rows without run ids
  fall back to the scene as the unit (``Unit.SCENE``), which is too narrow where a run holds several
  scenes. The interval is the percentile interval of the replicates' mean difference;
  the relative difference is that mean over the baseline's mean on the same draw, in percent.
- **seed-level t-interval** over the per-seed paired gaps, with the minimum detectable effect at 80 %
  power (``pctp_sumo.metrics.intervals``): with 3 seeds a percentile bootstrap over seeds cannot leave
  the range of the observed seed values, and the t-interval can.

The reading uses whichever interval is wider (``PairedDifference.reading``).

Sign convention: ``a − b``; for error metrics (lower is better) a negative difference means ``a`` is
better.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import pandas as pd

from pctp_sumo.metrics.intervals import LEVEL, enough_units, seed_interval

PAIR_KEYS = ("scenario_id", "track_id")
RUN_KEYS = ("run_id", "window_start")  # where a scene was cut: its simulation run and window start
BOOT_REPLICATES = 2000


class Unit(StrEnum):
    """The bootstrap's resampling unit."""

    RUN = "run"
    SCENE = "scene"


class Reading(StrEnum):
    """Which interval a finding is read with: the wider of the two."""

    BOOTSTRAP = "bootstrap"
    SEED = "seed"


@dataclass(frozen=True)
class PairedRows:
    """Two methods' values on the rows they share: ``a`` and ``b`` are (seeds, rows); ``cluster``
    (rows,) indexes ``clusters``, the resampling unit of each row (the same row set in every seed)."""

    a: np.ndarray
    b: np.ndarray
    cluster: np.ndarray
    clusters: list[str]
    seeds: list[int]
    unit: Unit = Unit.SCENE


def _read_with(boot: tuple[float, float], seed: tuple[float, float]) -> Reading:
    """The wider interval (the seed one only where it exists)."""
    wb, ws = boot[1] - boot[0], seed[1] - seed[0]
    return Reading.SEED if np.isfinite(ws) and not ws <= wb else Reading.BOOTSTRAP


class _Reads:
    """The reading of a paired difference or a gap change: the wider of its run-clustered bootstrap
    CI (``ci_*``) and its seed-level interval (``seed_*``), and what that interval says."""

    ci_low: float
    ci_high: float
    seed_low: float
    seed_high: float
    clusters: int
    seeds: int
    unit: Unit

    @property
    def reading(self) -> Reading:
        return _read_with((self.ci_low, self.ci_high), (self.seed_low, self.seed_high))

    @property
    def read_low(self) -> float:
        return self.seed_low if self.reading is Reading.SEED else self.ci_low

    @property
    def read_high(self) -> float:
        return self.seed_high if self.reading is Reading.SEED else self.ci_high

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval the reading uses excludes 0."""
        return self.read_low > 0 or self.read_high < 0

    @property
    def significant(self) -> bool:
        """The reading's interval excludes 0 and enough runs and seeds stand behind it."""
        return self.excludes_zero and enough_units(self.unit is Unit.RUN, self.clusters, self.seeds)


@dataclass(frozen=True)
class PairedDifference(_Reads):
    """Mean of ``a − b`` over the paired rows with its run-clustered bootstrap CI (``ci_*``) and its
    seed-level t-interval (``seed_*``, NaN with one seed); ``pct*`` relative to b's mean; ``mde`` the
    minimum detectable effect at 80 % power from the per-seed spread. Units are the metric's (metres
    for the displacement metrics, a rate for MR); ``pct*`` are percent."""

    mean_a: float
    mean_b: float
    diff: float
    ci_low: float
    ci_high: float
    pct: float
    pct_low: float
    pct_high: float
    seed_low: float
    seed_high: float
    pct_seed_low: float
    pct_seed_high: float
    mde: float
    pct_mde: float
    rows: int  # paired rows per seed (after the reduction to one per window and track)
    clusters: int  # resampling units (runs, or scenes where the rows have no run ids)
    seeds: int
    unit: Unit

    @property
    def pct_read_low(self) -> float:
        return self.pct_seed_low if self.reading is Reading.SEED else self.pct_low

    @property
    def pct_read_high(self) -> float:
        return self.pct_seed_high if self.reading is Reading.SEED else self.pct_high


def _pair_many(
    frames: Sequence[pd.DataFrame], value: str
) -> tuple[list[np.ndarray], np.ndarray, list[str], list[int], Unit]:
    """``value`` of each frame on the (seed, scenario_id, track_id) rows all of them share with a
    finite value, in the seeds all have, kept only if present in every one of those seeds; then, where
    every frame has ``RUN_KEYS``, reduced to the mean per (seed, run, window, track). Returns a
    (seeds, rows) array per frame, each row's cluster index, the clusters, the seeds and the unit."""
    with_runs = all(set(RUN_KEYS) <= set(f.columns) for f in frames)
    keys = ["seed", *PAIR_KEYS, *(RUN_KEYS if with_runs else ())]
    cols = [f"v{i}" for i in range(len(frames))]
    m = frames[0][[*keys, value]].rename(columns={value: cols[0]})
    for col, f in zip(cols[1:], frames[1:]):
        m = m.merge(f[[*keys, value]].rename(columns={value: col}), on=keys, validate="one_to_one")
    m = m[np.isfinite(m[cols].to_numpy(float)).all(axis=1)]
    seeds = sorted(set.intersection(*(set(f["seed"]) for f in frames)) & set(m["seed"]))
    m = m[m["seed"].isin(seeds)]
    per_row = m.groupby(list(PAIR_KEYS))["seed"].nunique()
    complete = per_row[per_row == len(seeds)].index
    m = m.set_index(list(PAIR_KEYS)).loc[complete].reset_index()
    if with_runs:
        m = m.groupby(["seed", *RUN_KEYS, "track_id"], as_index=False)[cols].mean()
        row_keys, unit_col, unit = ["seed", *RUN_KEYS, "track_id"], "run_id", Unit.RUN
    else:
        row_keys, unit_col, unit = keys, "scenario_id", Unit.SCENE
    m = m.sort_values(row_keys)
    n_rows = len(m) // max(len(seeds), 1)
    values = [m[c].to_numpy(float).reshape(len(seeds), n_rows) for c in cols]
    first = m[m["seed"] == seeds[0]] if seeds else m
    codes, clusters = pd.factorize(first[unit_col].astype(str), sort=True)
    return values, np.asarray(codes), [str(s) for s in clusters], [int(s) for s in seeds], unit


def pair_rows(a: pd.DataFrame, b: pd.DataFrame, value: str) -> PairedRows:
    """``a`` and ``b``: one row per (seed, scenario_id, track_id) with the column ``value`` (and,
    for run-clustered intervals, ``run_id`` and ``window_start``). Rows are kept where both have a
    finite value, in the seeds both have, and only if present in every one of those seeds (so the same
    agents count in each seed)."""
    (va, vb), codes, clusters, seeds, unit = _pair_many([a, b], value)
    return PairedRows(va, vb, codes, clusters, seeds, unit)


def _weights(rng: np.random.Generator, n: int, n_boot: int) -> np.ndarray:
    """(n_boot, n) draw counts of n units drawn with replacement, per replicate."""
    draws = rng.integers(0, n, (n_boot, n)) + n * np.arange(n_boot)[:, None]
    return np.bincount(draws.ravel(), minlength=n_boot * n).reshape(n_boot, n).astype(float)


def _replicate_totals(
    values: Sequence[np.ndarray], cluster: np.ndarray, n_clusters: int, n_boot: int, seed: int
) -> tuple[list[np.ndarray], np.ndarray]:
    """Crossed bootstrap: per replicate, the total of each (seeds, rows) array over the drawn seeds
    and clusters (the same draws for every array), and the replicate's row count."""
    n_seeds = values[0].shape[0]
    count = np.bincount(cluster, minlength=n_clusters).astype(float)
    rng = np.random.default_rng(seed)
    seed_w = _weights(rng, n_seeds, n_boot)
    cluster_w = _weights(rng, n_clusters, n_boot)
    totals = []
    for v in values:
        # per (seed, cluster) sums; replicate r: sum over s, c of seed_w[r,s] * cluster_w[r,c] * sums[s,c]
        sums = np.stack([np.bincount(cluster, weights=v[s], minlength=n_clusters) for s in range(n_seeds)])
        totals.append(np.einsum("rs,sc,rc->r", seed_w, sums, cluster_w))
    return totals, seed_w.sum(1) * (cluster_w @ count)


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
    pairs: PairedRows, n_boot: int = BOOT_REPLICATES, seed: int = 0, level: float = LEVEL
) -> PairedDifference:
    """The mean difference ``a − b``, its percentile CI from ``n_boot`` crossed replicates and its
    seed-level t-interval and MDE."""
    n_seeds, n_rows = pairs.a.shape
    n_clusters = len(pairs.clusters)
    if n_seeds == 0 or n_rows == 0:
        nan = float("nan")
        return PairedDifference(*[nan] * 14, 0, 0, n_seeds, pairs.unit)
    (tot_a, tot_b), n = _replicate_totals([pairs.a, pairs.b], pairs.cluster, n_clusters, n_boot, seed)
    lo, hi = _interval((tot_a - tot_b) / n, level)
    plo, phi = _interval(_pct(tot_a, tot_b), level)
    per_a, per_b = pairs.a.mean(1), pairs.b.mean(1)
    s_abs, s_pct = seed_interval(per_a - per_b, level), seed_interval(_pct(per_a, per_b), level)
    mean_a, mean_b = float(pairs.a.mean()), float(pairs.b.mean())
    return PairedDifference(
        mean_a, mean_b, mean_a - mean_b, lo, hi, float(_pct(mean_a, mean_b)), plo, phi,
        s_abs.low, s_abs.high, s_pct.low, s_pct.high, s_abs.mde, s_pct.mde,
        n_rows, n_clusters, n_seeds, pairs.unit,
    )  # fmt: skip


@dataclass(frozen=True)
class GapChange(_Reads):
    """How the relative difference a − b (% of b) moves from a ``near`` setting to a ``far`` one (e.g.
    a short and a long horizon) on the same agents and seeds: ``change = far_pct − near_pct`` in
    percentage points, with its run-clustered bootstrap CI (``ci_*``), its seed-level t-interval
    (``seed_*``) and the MDE from the per-seed changes."""

    near_pct: float
    far_pct: float
    change: float
    ci_low: float
    ci_high: float
    seed_low: float
    seed_high: float
    mde: float
    rows: int
    clusters: int
    seeds: int
    unit: Unit


def bootstrap_gap_change(
    near_a: pd.DataFrame,
    near_b: pd.DataFrame,
    far_a: pd.DataFrame,
    far_b: pd.DataFrame,
    value: str,
    n_boot: int = BOOT_REPLICATES,
    seed: int = 0,
    level: float = LEVEL,
) -> GapChange:
    """``far_pct − near_pct`` of ``value`` on the rows all four frames share, with a percentile CI from
    crossed replicates that draw the same runs and seeds for both settings (the two gaps are measured
    on the same agents, so their difference is far tighter than two separate CIs suggest), and the
    t-interval of the per-seed changes."""
    vals, cluster, clusters, seeds, unit = _pair_many([near_a, near_b, far_a, far_b], value)
    n_rows = vals[0].shape[1]
    if not seeds or n_rows == 0:
        nan = float("nan")
        return GapChange(*[nan] * 8, 0, 0, len(seeds), unit)
    tots, _ = _replicate_totals(vals, cluster, len(clusters), n_boot, seed)
    lo, hi = _interval(_pct(tots[2], tots[3]) - _pct(tots[0], tots[1]), level)
    per = [v.mean(1) for v in vals]
    s = seed_interval(_pct(per[2], per[3]) - _pct(per[0], per[1]), level)
    near, far = (float(_pct(vals[i].mean(), vals[i + 1].mean())) for i in (0, 2))
    return GapChange(
        near, far, far - near, lo, hi, s.low, s.high, s.mde, n_rows, len(clusters), len(seeds), unit
    )


def paired_differences(
    a: pd.DataFrame, b: pd.DataFrame, metrics: Sequence[str], n_boot: int = BOOT_REPLICATES, seed: int = 0
) -> dict[str, PairedDifference]:
    """``bootstrap_paired`` of every metric column in ``metrics`` (each paired on its own finite rows)."""
    return {m: bootstrap_paired(pair_rows(a, b, m), n_boot=n_boot, seed=seed) for m in metrics}
