"""The paired comparison behind the study report: rows paired on (seed, scene, agent), reduced to one
per (run, window, agent), bootstrap CIs over runs (or scenes) and seeds and seed-level t-intervals
checked against cases worked out by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pctp_sumo.metrics.intervals import seed_interval
from pctp_sumo.metrics.paired import (
    Reading,
    Unit,
    bootstrap_gap_change,
    bootstrap_paired,
    pair_rows,
    paired_differences,
)


def rows(values: dict[tuple[int, str, str], float], name: str = "m") -> pd.DataFrame:
    return pd.DataFrame(
        [{"seed": s, "scenario_id": c, "track_id": t, name: v} for (s, c, t), v in values.items()]
    )


def test_two_scene_bootstrap_matches_hand_computation() -> None:
    # differences 0 and 1 on two scenes: a replicate's mean is 0, 0.5 or 1 with chance 1/4, 1/2, 1/4,
    # so the 95 % percentile interval is [0, 1]; b is 1 everywhere, so the % interval is [0, 100]
    a = rows({(0, "x", "1"): 1.0, (0, "y", "1"): 2.0})
    b = rows({(0, "x", "1"): 1.0, (0, "y", "1"): 1.0})
    d = bootstrap_paired(pair_rows(a, b, "m"), n_boot=4000)
    assert (d.diff, d.ci_low, d.ci_high) == (0.5, 0.0, 1.0)
    assert (d.pct, d.pct_low, d.pct_high) == (50.0, 0.0, 100.0)
    assert (d.rows, d.clusters, d.seeds) == (2, 2, 1)
    assert not d.excludes_zero


def test_scene_is_the_resampling_unit() -> None:
    # scene x has two agents with difference +1, scene y one with -2: a draw of two scenes gives
    # xx -> 1, xy -> (1 + 1 - 2) / 3 = 0, yy -> -2; nothing else is possible
    a = rows({(0, "x", "1"): 2.0, (0, "x", "2"): 2.0, (0, "y", "1"): 0.0})
    b = rows({(0, "x", "1"): 1.0, (0, "x", "2"): 1.0, (0, "y", "1"): 2.0})
    d = bootstrap_paired(pair_rows(a, b, "m"), n_boot=4000)
    assert d.diff == pytest.approx(0.0)
    assert (d.ci_low, d.ci_high) == (-2.0, 1.0)


def test_constant_difference_has_a_zero_width_interval_over_seeds_and_scenes() -> None:
    rng = np.random.default_rng(1)
    base = {(s, f"c{c}", "0"): float(rng.uniform(1, 5)) for s in range(3) for c in range(20)}
    a = rows({k: v - 0.3 for k, v in base.items()})
    d = bootstrap_paired(pair_rows(a, rows(base), "m"))
    assert d.seeds == 3 and d.clusters == 20
    assert (
        d.diff == pytest.approx(-0.3) and d.ci_low == pytest.approx(-0.3) and d.ci_high == pytest.approx(-0.3)
    )
    assert d.excludes_zero


def test_pairing_uses_only_the_agents_both_methods_scored_in_every_seed() -> None:
    a = rows(
        {(s, c, "7"): 10.0 * s + i for s in (0, 1) for i, c in enumerate(("s1", "s2", "s3"))}
        | {(2, "s2", "7"): 99.0}  # a seed b does not have
    )
    b_vals = {(s, c, "7"): 1.0 for s in (0, 1) for c in ("s2", "s3", "s4")}
    b_vals.pop((1, "s3", "7"))  # s3 scored by b in seed 0 only: dropped in both seeds
    b = rows(b_vals).sample(frac=1.0, random_state=0)  # order must not matter
    p = pair_rows(a, b, "m")
    assert p.seeds == [0, 1] and p.clusters == ["s2"] and p.unit is Unit.SCENE
    np.testing.assert_array_equal(p.a, [[1.0], [11.0]])
    np.testing.assert_array_equal(p.b, [[1.0], [1.0]])
    assert paired_differences(a, b, ["m"])["m"].diff == pytest.approx(5.0)


def test_rows_without_a_finite_value_are_left_out() -> None:
    a = rows({(0, "x", "1"): 1.0, (0, "y", "1"): float("nan")})
    b = rows({(0, "x", "1"): 3.0, (0, "y", "1"): 1.0})
    d = bootstrap_paired(pair_rows(a, b, "m"))
    assert d.rows == 1 and d.diff == -2.0


def test_gap_change_is_exact_when_each_gap_is_constant() -> None:
    # a is 10 % below b at the near horizon and 30 % below at the far one, on every agent: every
    # replicate's change is -20 points, whatever scenes and seeds it draws
    rng = np.random.default_rng(2)
    near = {(s, f"c{c}", "0"): float(rng.uniform(1, 5)) for s in range(3) for c in range(15)}
    far = {k: 4.0 * v + float(rng.uniform(0, 1)) for k, v in near.items()}
    g = bootstrap_gap_change(
        rows({k: 0.9 * v for k, v in near.items()}), rows(near),
        rows({k: 0.7 * v for k, v in far.items()}), rows(far), "m",
    )  # fmt: skip
    assert (g.near_pct, g.far_pct) == (pytest.approx(-10.0), pytest.approx(-30.0))
    assert g.change == pytest.approx(-20.0)
    assert g.ci_low == pytest.approx(-20.0) and g.ci_high == pytest.approx(-20.0) and g.excludes_zero
    assert (g.rows, g.clusters, g.seeds) == (15, 15, 3)


def test_gap_change_draws_the_same_scenes_for_both_settings() -> None:
    # two scenes; near gap +100 % on x and 0 on y, the far gap the same per scene: with shared draws
    # the change is 0 in every replicate (independent draws would give a wide interval)
    a_near = rows({(0, "x", "1"): 2.0, (0, "y", "1"): 1.0})
    b_near = rows({(0, "x", "1"): 1.0, (0, "y", "1"): 1.0})
    g = bootstrap_gap_change(a_near, b_near, a_near, b_near, "m", n_boot=500)
    assert (g.change, g.ci_low, g.ci_high) == (0.0, 0.0, 0.0) and not g.excludes_zero
    # an agent the far setting lacks is dropped from both: only scene x remains
    g = bootstrap_gap_change(a_near, b_near, a_near.iloc[:1], b_near, "m")
    assert g.rows == 1 and g.near_pct == pytest.approx(100.0)


def with_runs(df: pd.DataFrame, where: dict[str, tuple[str, int]]) -> pd.DataFrame:
    """``df`` with each scene's (run_id, window_start) from ``where``."""
    return df.assign(
        run_id=df["scenario_id"].map(lambda c: where[c][0]),
        window_start=df["scenario_id"].map(lambda c: where[c][1]),
    )


def test_the_run_is_the_resampling_unit_when_the_rows_name_it() -> None:
    # the same two-scene case as above, but x and y come from one run: every replicate draws that
    # run with both scenes, so the interval collapses onto the mean
    a = rows({(0, "x", "1"): 2.0, (0, "y", "1"): 1.0})
    b = rows({(0, "x", "1"): 1.0, (0, "y", "1"): 1.0})
    where = {"x": ("r0", 0), "y": ("r0", 170)}
    d = bootstrap_paired(pair_rows(with_runs(a, where), with_runs(b, where), "m"), n_boot=500)
    assert d.unit is Unit.RUN and (d.rows, d.clusters) == (2, 1)
    assert (d.diff, d.ci_low, d.ci_high) == (0.5, 0.5, 0.5)


def test_focal_siblings_of_one_window_count_an_agent_once() -> None:
    # scenes x and y are two focal agents of one window: agent 5 is scored in both (same inputs),
    # so it is one row; agent 6 of another run's window is the other
    a = rows({(0, "x", "5"): 3.0, (0, "y", "5"): 3.0, (0, "z", "6"): 1.0})
    b = rows({(0, "x", "5"): 1.0, (0, "y", "5"): 1.0, (0, "z", "6"): 1.0})
    where = {"x": ("r0", 0), "y": ("r0", 0), "z": ("r1", 0)}
    p = pair_rows(with_runs(a, where), with_runs(b, where), "m")
    assert p.clusters == ["r0", "r1"] and p.unit is Unit.RUN
    np.testing.assert_array_equal(p.a, [[3.0, 1.0]])
    assert bootstrap_paired(p).diff == pytest.approx(1.0)  # (2 + 0) / 2, not (2 + 2 + 0) / 3


def test_seed_interval_is_the_t_interval_of_the_per_seed_gaps() -> None:
    # gaps -1, 0, +1: mean 0, sd 1, t(2, 0.975) = 4.3027, t(2, 0.80) = 1.0607
    s = seed_interval(np.array([-1.0, 0.0, 1.0]))
    assert s.mean == 0.0 and s.sd == pytest.approx(1.0)
    assert s.high == pytest.approx(4.302653 / np.sqrt(3), rel=1e-5) and s.low == pytest.approx(-s.high)
    assert s.mde == pytest.approx((4.302653 + 1.060660) / np.sqrt(3), rel=1e-5)
    one = seed_interval(np.array([2.0]))
    assert one.mean == 2.0 and np.isnan(one.low) and np.isnan(one.mde)


def test_the_reading_uses_the_wider_interval() -> None:
    # per-seed gaps -0.1, -0.2, -0.9 on identical agents: the bootstrap over 3 seeds stays inside
    # [-0.9, -0.1], the t-interval does not and crosses 0, so the reading is the seed one
    base = {(s, f"c{c}", "0"): 5.0 for s in range(3) for c in range(10)}
    shift = {0: -0.1, 1: -0.2, 2: -0.9}
    a = rows({k: v + shift[k[0]] for k, v in base.items()})
    d = bootstrap_paired(pair_rows(a, rows(base), "m"))
    assert d.ci_low >= -0.9 - 1e-9 and d.ci_high <= -0.1 + 1e-9 and d.ci_high < 0
    assert d.reading is Reading.SEED and d.read_low == d.seed_low < -0.9 and d.read_high > 0
    assert not d.excludes_zero
    assert d.pct_read_low == d.pct_seed_low and d.pct_mde > 0
    # one seed: no seed-level interval, the bootstrap is read
    one = bootstrap_paired(pair_rows(a[a["seed"] == 0], rows(base)[rows(base)["seed"] == 0], "m"))
    assert one.reading is Reading.BOOTSTRAP and one.excludes_zero and np.isnan(one.mde)
