"""Seed-level statistics of a paired comparison: a t-interval over per-seed gaps and the minimum
detectable effect.

With n training seeds, each seed's paired gap (method a − method b on the same agents) is one draw of
the seed-to-seed variation. The classic interval is mean ± t(n − 1, 0.975) · sd / √n; the minimum
detectable effect at 80 % power is (t(n − 1, 0.975) + t(n − 1, 0.80)) · sd / √n. Both are NaN with
fewer than 2 seeds (one seed says nothing about the spread).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from scipy import stats

LEVEL: Final = 0.95  # two-sided confidence level of every interval
POWER: Final = 0.80  # power at which the minimum detectable effect is stated
# A finding is called significant only with at least this many independent simulation runs and
# training seeds behind it (fewer runs: the cluster bootstrap is unreliable; one seed: the seed
# variation is not measured at all).
MIN_RUNS: Final = 20
MIN_SEEDS: Final = 2


def enough_units(unit_is_run: bool, runs: int, seeds: int) -> bool:
    """Whether a comparison has the independent units a significant finding needs: rows that name
    their simulation runs, at least ``MIN_RUNS`` of them and ``MIN_SEEDS`` seeds."""
    return unit_is_run and runs >= MIN_RUNS and seeds >= MIN_SEEDS


@dataclass(frozen=True)
class SeedInterval:
    """The per-seed gaps' mean, t-interval and minimum detectable effect (units of the gaps)."""

    mean: float
    low: float
    high: float
    sd: float  # sample sd of the per-seed gaps
    mde: float  # minimum detectable effect at POWER
    seeds: int


def seed_interval(gaps: np.ndarray, level: float = LEVEL, power: float = POWER) -> SeedInterval:
    """The t-interval and MDE of the finite values of ``gaps`` (one per seed)."""
    g = np.asarray(gaps, float)
    g = g[np.isfinite(g)]
    n = len(g)
    mean = float(g.mean()) if n else float("nan")
    if n < 2:
        nan = float("nan")
        return SeedInterval(mean, nan, nan, nan, nan, n)
    sd = float(g.std(ddof=1))
    se = sd / np.sqrt(n)
    t_ci = float(stats.t.ppf(0.5 + level / 2, n - 1))
    t_pw = float(stats.t.ppf(power, n - 1))
    return SeedInterval(mean, mean - t_ci * se, mean + t_ci * se, sd, (t_ci + t_pw) * se, n)
