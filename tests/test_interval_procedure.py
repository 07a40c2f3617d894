"""The interval procedure the reports read with, checked on simulated null studies: two methods with
no true difference, scored on agents grouped as the splits group them (runs × windows × focal
agents, 3 training seeds), with a random run-, window- or seed-level effect on their gap. A 95 %
interval should exclude 0 in about 5 % of such studies; the test allows 7.5 %. The scene bootstrap
the reports used before (scenes resampled as if independent, percentile interval only) fails this at
the retired test split's shape, and a test keeps saying so. Rates are printed (``pytest -s``)."""

from __future__ import annotations

import numpy as np
import pytest

from pctp_sumo.metrics.paired import PairedRows, Unit, bootstrap_paired

STUDIES = 200
REPLICATES = 500
MAX_RATE = 0.075
SEEDS = 3
# the independent splits: 200 runs x 5 non-overlapping windows x 1 focal agent (1,000 scenes)
STUDY_SHAPE = (200, 5, 1)
# the retired test split: about 17 runs x 10 overlapping windows x 6 focal agents
RETIRED_SHAPE = (17, 10, 6)
BASE_M, AGENT_SD_M = 8.0, 1.0  # the baseline's mean error and the per-agent sd of the gap, metres
EFFECT_SD = {"run": 0.3, "window": 0.3, "seed": 0.03 * BASE_M}  # metres


def null_study(
    rng: np.random.Generator, shape: tuple[int, int, int], kind: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, run of each row): a − b has mean 0 plus one random effect of ``kind``."""
    runs, windows, focal = shape
    n = runs * windows * focal
    run = np.repeat(np.arange(runs), windows * focal)
    window = np.repeat(np.arange(runs * windows), focal)
    b = BASE_M + rng.normal(0, 3.0, n) + rng.normal(0, 1.0, (SEEDS, n))
    gap = rng.normal(0, AGENT_SD_M, (SEEDS, n))
    sd = EFFECT_SD[kind]
    if kind == "run":
        gap += rng.normal(0, sd, runs)[run]
    elif kind == "window":
        gap += rng.normal(0, sd, runs * windows)[window]
    else:
        gap += rng.normal(0, sd, (SEEDS, 1))
    return b + gap, b, run


def false_positive_rate(shape: tuple[int, int, int], kind: str, unit: Unit, reading: bool) -> float:
    """Share of null studies whose interval excludes 0: the reading's interval (``reading``), or the
    percentile bootstrap alone; resampling runs or scenes (``unit``)."""
    rng = np.random.default_rng(7)
    hits = 0
    for i in range(STUDIES):
        a, b, run = null_study(rng, shape, kind)
        cluster = run if unit is Unit.RUN else np.arange(a.shape[1])
        pairs = PairedRows(
            a, b, cluster, [str(c) for c in range(cluster.max() + 1)], list(range(SEEDS)), unit
        )
        d = bootstrap_paired(pairs, n_boot=REPLICATES, seed=i)
        hits += d.excludes_zero if reading else (d.ci_low > 0 or d.ci_high < 0)
    return hits / STUDIES


@pytest.mark.parametrize("kind", ["run", "window", "seed"])
def test_the_reading_interval_holds_its_level_at_the_study_shape(kind: str) -> None:
    rate = false_positive_rate(STUDY_SHAPE, kind, Unit.RUN, reading=True)
    print(f"\nrun-clustered + seed-level, wider one, {STUDY_SHAPE} x {SEEDS} seeds, {kind} effect: "
          f"{100 * rate:.1f} % of {STUDIES} null studies exclude 0")  # fmt: skip
    assert rate <= MAX_RATE


@pytest.mark.parametrize("kind", ["run", "seed"])
def test_the_reading_interval_holds_its_level_with_few_large_runs(kind: str) -> None:
    rate = false_positive_rate(RETIRED_SHAPE, kind, Unit.RUN, reading=True)
    print(f"\nrun-clustered + seed-level, wider one, {RETIRED_SHAPE} x {SEEDS} seeds, {kind} effect: "
          f"{100 * rate:.1f} % of {STUDIES} null studies exclude 0")  # fmt: skip
    assert rate <= MAX_RATE


@pytest.mark.parametrize("kind", ["run", "seed"])
def test_the_scene_bootstrap_fails_at_the_retired_shape(kind: str) -> None:
    rate = false_positive_rate(RETIRED_SHAPE, kind, Unit.SCENE, reading=False)
    print(f"\nscene bootstrap alone (the old procedure), {RETIRED_SHAPE} x {SEEDS} seeds, {kind} effect: "
          f"{100 * rate:.1f} % of {STUDIES} null studies exclude 0")  # fmt: skip
    assert rate > 2 * MAX_RATE
