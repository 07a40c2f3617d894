"""What the pictures draw: the report's plots and ``viz``'s scene, checked on their artists (lines,
bars, colours, data, view extents), not only on the PNG they end up in."""

from __future__ import annotations

from pathlib import Path

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
import pytest

from pctp_sumo.data.reader import read_map, read_scenario
from pctp_sumo.evaluation import viz
from pctp_sumo.sweep import plots
from pctp_sumo.training.predict import Predictions


@pytest.fixture()
def figures(monkeypatch: pytest.MonkeyPatch) -> list:
    """The figures the plot functions save, kept open for inspection."""
    saved: list = []

    def keep(fig, path: Path) -> Path:
        saved.append(fig)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    return saved


def _summary() -> pd.DataFrame:
    rows = []
    for label, factor in (("pctp", 1.0), ("qcnet", 1.2)):
        for h in (6.0, 3.0):  # unsorted on purpose: lines must be drawn in horizon order
            rec = {"family": "methods", "label": label, "horizon_s": h}
            for m in plots.MAIN_METRICS:
                rec[f"{m}_mean"], rec[f"{m}_std"] = factor * h, 0.1 * h
            rows.append(rec)
    return pd.DataFrame(rows)


def _xy(line) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def _errorbar_lines(ax) -> list:
    """The data lines of an axes' errorbar containers (one per label), in drawing order."""
    return [c.lines[0] for c in ax.containers]


def test_metric_vs_horizon_draws_a_line_per_method_per_metric(figures: list, tmp_path: Path) -> None:
    plots.metric_vs_horizon(_summary(), tmp_path / "m.png")
    (fig,) = figures
    axes = fig.axes
    assert len(axes) == len(plots.MAIN_METRICS)
    for ax, m in zip(axes, plots.MAIN_METRICS):
        assert ax.get_ylabel() == plots.LABELS[m] and ax.get_xlabel() == "horizon (s)"
        lines = _errorbar_lines(ax)
        assert [c.get_label() for c in ax.containers] == ["pctp", "qcnet"]
        for ln, factor in zip(lines, (1.0, 1.2)):
            np.testing.assert_allclose(_xy(ln)[0], [3.0, 6.0])
            np.testing.assert_allclose(_xy(ln)[1], [3.0 * factor, 6.0 * factor])
        # the two methods in two different colours
        assert lines[0].get_color() != lines[1].get_color()
    assert [t.get_text() for t in axes[0].get_legend().get_texts()] == ["pctp", "qcnet"]


def test_gain_vs_horizon_has_a_zero_line_and_the_gains(figures: list, tmp_path: Path) -> None:
    gains = pd.DataFrame(
        [{"baseline": "cv", "horizon_s": h, **{f"{m}_{s}": v for m in plots.MAIN_METRICS for s, v in
          (("mean", 10.0 * h), ("std", 1.0))}} for h in (3.0, 6.0)]
    )  # fmt: skip
    plots.gain_vs_horizon(gains, tmp_path / "g.png")
    ax = figures[0].axes[0]
    (line,) = _errorbar_lines(ax)
    np.testing.assert_allclose(_xy(line)[1], [30.0, 60.0])
    zero = [ln for ln in ax.lines if list(ln.get_ydata()) == [0.0, 0.0]]
    assert zero and mcolors.to_hex(zero[0].get_color()) == "#000000"


def test_grouped_bars_heights_are_the_means(figures: list, tmp_path: Path) -> None:
    plots.grouped_bars(_summary(), tmp_path / "b.png", "schedules")
    ax = figures[0].axes[0]
    bars = [p for c in ax.containers if hasattr(c, "patches") for p in c.patches]
    assert len(bars) == 4  # 2 labels × 2 horizons
    np.testing.assert_allclose(sorted(b.get_height() for b in bars), [3.0, 3.6, 6.0, 7.2])
    assert [t.get_text() for t in ax.get_xticklabels()] == ["3 s", "6 s"]
    assert figures[0]._suptitle.get_text() == "schedules"


def test_metric_vs_cut_draws_each_cut(figures: list, tmp_path: Path) -> None:
    cuts = pd.DataFrame(
        [{"label": "pctp", "cut_s": c, "horizon_s": 6.0, "minFDE_6_mean": c / 2, "minFDE_6_std": 0.0}
         for c in (6.0, 1.0, 3.0)]
    )  # fmt: skip
    plots.metric_vs_cut(cuts, tmp_path / "c.png")
    (line,) = _errorbar_lines(figures[0].axes[0])
    np.testing.assert_allclose(_xy(line)[0], [1.0, 3.0, 6.0])
    np.testing.assert_allclose(_xy(line)[1], [0.5, 1.5, 3.0])


def _scene(write_scenario, tmp_path: Path):
    d = write_scenario(tmp_path / "val", "v1", np.random.default_rng(4))
    return read_scenario(d / "scenario_v1.parquet"), read_map(d / "log_map_archive_v1.json")


def _lines(ax, colour: str) -> list:
    return [ln for ln in ax.lines if mcolors.to_hex(ln.get_color()) == mcolors.to_hex(colour)]


def test_scene_draws_map_histories_and_the_focal_future(write_scenario, tmp_path: Path) -> None:
    scenario, static_map = _scene(write_scenario, tmp_path)
    fig = viz.scene_figure(scenario, static_map)
    ax = fig.axes[0]
    focal = scenario.focal_track
    h = scenario.num_observed
    history = [ln for ln in _lines(ax, "tab:orange") if len(ln.get_xdata()) > 1]
    (line,) = history
    np.testing.assert_allclose(np.c_[line.get_xdata(), line.get_ydata()], focal.position[focal.timesteps < h])
    (gt,) = [ln for ln in _lines(ax, "black") if ln.get_linestyle() == "--"]
    np.testing.assert_allclose(
        np.c_[gt.get_xdata(), gt.get_ydata()], focal.position[focal.timesteps >= h - 1]
    )
    # the ego in teal; the other observed tracks in blue (one history line each)
    assert len([ln for ln in _lines(ax, "teal") if len(ln.get_xdata()) > 1]) == 1
    others = [
        t for t in scenario.tracks if t.track_id not in ("AV", focal.track_id) and (t.timesteps < h).any()
    ]
    assert len([ln for ln in _lines(ax, "tab:blue") if len(ln.get_xdata()) > 1]) == len(others)
    # drivable area (grey fill) and the hatched crosswalk
    fills = [p for p in ax.patches if p.get_fill() and mcolors.to_hex(p.get_facecolor()) == "#e6e6e6"]
    assert len(fills) == len(static_map.drivable_areas)
    assert len([p for p in ax.patches if p.get_hatch()]) == len(static_map.pedestrian_crossings)
    # the view holds the focal track with a margin, square
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < focal.position[:, 0].min() and focal.position[:, 0].max() < x1
    assert y0 < focal.position[:, 1].min() and focal.position[:, 1].max() < y1
    assert x1 - x0 == pytest.approx(y1 - y0)
    assert ax.get_title() == "scenario v1"


def test_scene_draws_each_mode_by_probability_with_its_pivots(write_scenario, tmp_path: Path) -> None:
    scenario, static_map = _scene(write_scenario, tmp_path)
    focal = scenario.focal_track
    start = focal.position[focal.timesteps < scenario.num_observed][-1]
    k, f = 3, 60
    steps = np.arange(1, f + 1)[:, None]
    loc = np.stack([start[:2] + steps * [1.0, 0.1 * i] for i in range(k)])[None]  # (1, K, F, 2)
    prob = np.array([[0.2, 0.5, 0.3]])
    pivots = [loc[:, :, [f - 1]], loc[:, :, [29, 59]]]
    preds = Predictions(["v1"], ["1"], ["vehicle"], loc, prob, loc[:, 0], np.ones((1, f), bool),
                        np.zeros((1, 2)), np.zeros(1), pivots)  # fmt: skip

    class Info:  # what scene_figure reads of a RunInfo
        horizon, method, run_dir = f, "pctp", Path("runs/demo")

    ax = viz.scene_figure(scenario, static_map, preds, Info()).axes[0]
    modes = [ln for ln in ax.lines if ln.get_zorder() == 7]
    assert len(modes) == k
    # drawn most probable first, in the mode colours, thicker for the likelier mode, from the start
    order = np.argsort(-prob[0])
    for rank, (ln, mode) in enumerate(zip(modes, order)):
        assert ln.get_color() == viz.MODE_COLOURS[rank]
        np.testing.assert_allclose(ln.get_xydata()[0], start[:2])
        np.testing.assert_allclose(ln.get_xydata()[1:], loc[0, mode])
    assert modes[0].get_linewidth() > modes[1].get_linewidth() > modes[2].get_linewidth()
    assert [t.get_text() for t in ax.texts] == ["0.50", "0.30", "0.20"]
    # one marker set per (mode, level): stars for the coarse level, squares for the next
    markers = [ln for ln in ax.lines if ln.get_zorder() == 8]
    assert [ln.get_marker() for ln in markers] == ["*", "s"] * k
    assert [len(ln.get_xdata()) for ln in markers] == [1, 2] * k
    assert "runs/demo".split("/")[-1] in ax.get_title() and "pivots of 2 levels" in ax.get_title()
