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


def _boxes(ax) -> list:
    return [p for p in ax.patches if p.get_zorder() == 6]


@pytest.mark.parametrize(
    ("heading", "front_left"),
    [(0.0, (2.0, 0.5)), (np.pi / 2, (-0.5, 2.0)), (np.pi, (-2.0, -0.5)), (-np.pi / 2, (0.5, -2.0))],
)
def test_box_corners_put_the_length_along_the_heading(heading: float, front_left: tuple) -> None:
    # a 4 m x 1 m box at the origin: its front-left corner is 2 m ahead and 0.5 m to the left
    corners = viz.box_corners(np.zeros(2), heading, 4.0, 1.0)
    np.testing.assert_allclose(corners[0], front_left, atol=1e-12)
    np.testing.assert_allclose(corners[2], -np.asarray(front_left), atol=1e-12)  # rear-right
    np.testing.assert_allclose(corners.mean(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(corners[0] - corners[1]), 1.0)  # the front edge: the width
    np.testing.assert_allclose(np.linalg.norm(corners[1] - corners[2]), 4.0)  # a side: the length
    moved = viz.box_corners(np.array([10.0, -3.0]), heading, 4.0, 1.0)
    np.testing.assert_allclose(moved - corners, np.broadcast_to([10.0, -3.0], (4, 2)))


def test_scene_draws_map_histories_boxes_and_the_focal_future(write_scenario, tmp_path: Path) -> None:
    scenario, static_map = _scene(write_scenario, tmp_path)
    fig = viz.scene_figure(scenario, static_map)
    ax = fig.axes[0]
    focal = scenario.focal_track
    h = scenario.num_observed
    history = [ln for ln in _lines(ax, viz.FOCAL_HISTORY_COLOUR) if len(ln.get_xdata()) > 1]
    (line,) = history
    np.testing.assert_allclose(np.c_[line.get_xdata(), line.get_ydata()], focal.position[focal.timesteps < h])
    (gt,) = [ln for ln in _lines(ax, "black") if ln.get_linestyle() == "--"]
    np.testing.assert_allclose(
        np.c_[gt.get_xdata(), gt.get_ydata()], focal.position[focal.timesteps >= h - 1]
    )
    # one history line per other observed track, in its type's colour (the ego in teal)
    for track in scenario.tracks:
        if track.track_id == focal.track_id or not (track.timesteps < h).any():
            continue
        mine = [ln for ln in _lines(ax, viz.track_colour(track)) if ln.get_zorder() == 3]
        xy = track.position[track.timesteps < h]
        assert any(np.allclose(np.c_[ln.get_xdata(), ln.get_ydata()], xy) for ln in mine), track.track_id
    # one oriented box per track present at the last observed step, in its type's colour, at its pose
    present = [t for t in scenario.tracks if (t.timesteps == h - 1).any()]
    boxes = _boxes(ax)
    assert len(boxes) == len(present)
    for track, box in zip(present, boxes):
        i = int(np.flatnonzero(track.timesteps == h - 1)[0])
        style = viz.TYPE_STYLES[track.object_type]
        want = viz.box_corners(track.position[i], float(track.heading[i]), style.length_m, style.width_m)
        np.testing.assert_allclose(box.get_xy()[:4], want)
        assert mcolors.to_hex(box.get_facecolor()) == mcolors.to_hex(viz.track_colour(track))
        focal_box = track.track_id == focal.track_id
        assert (mcolors.to_hex(box.get_edgecolor()) == "#000000") == focal_box
    # drivable area (grey fill) and the hatched crosswalk
    fills = [p for p in ax.patches if p.get_fill() and mcolors.to_hex(p.get_facecolor()) == "#e6e6e6"]
    assert len(fills) == len(static_map.drivable_areas)
    assert len([p for p in ax.patches if p.get_hatch()]) == len(static_map.pedestrian_crossings)
    # the legend names the styles and the types present, and nothing else
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    types = sorted({t.object_type.value for t in scenario.tracks})
    assert legend[:3] == ["focal history", "ground-truth future", "AV (ego)"]
    assert sorted(legend[3:]) == types
    # the view holds the focal track with a margin, square
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < focal.position[:, 0].min() and focal.position[:, 0].max() < x1
    assert y0 < focal.position[:, 1].min() and focal.position[:, 1].max() < y1
    assert x1 - x0 == pytest.approx(y1 - y0)
    assert ax.get_title() == "scenario v1"


def test_mode_colours_are_distinct_from_every_track_style() -> None:
    others = {mcolors.to_hex(s.colour) for s in viz.TYPE_STYLES.values()}
    others |= {mcolors.to_hex(viz.AV_COLOUR), mcolors.to_hex(viz.FOCAL_HISTORY_COLOUR), "#000000"}
    modes = [mcolors.to_hex(c) for c in viz.MODE_COLOURS]
    assert len(set(modes)) == len(modes) and not set(modes) & others


def _predictions(scenario, rows: list[str], prob: np.ndarray, k: int = 3, f: int = 60) -> Predictions:
    """Straight fanned-out futures from each row's last observed position, with two pivot levels."""
    h = scenario.num_observed
    tracks = {t.track_id: t for t in scenario.tracks}
    steps = np.arange(1, f + 1)[:, None]
    loc = np.stack([np.stack([tracks[r].position[tracks[r].timesteps < h][-1, :2] + steps * [1.0, 0.1 * i]
                              for i in range(k)]) for r in rows])  # fmt: skip
    pivots = [loc[:, :, [f - 1]], loc[:, :, [29, 59]]]
    n = len(rows)
    return Predictions([scenario.scenario_id] * n, rows, ["vehicle"] * n, loc, prob, loc[:, 0],
                       np.ones((n, f), bool), np.zeros((n, 2)), np.zeros(n), pivots)  # fmt: skip


class _Info:  # what scene_figure reads of a RunInfo
    horizon, method, run_dir = 60, "pctp", Path("runs/demo")


def test_scene_draws_each_mode_by_probability_with_its_pivots(write_scenario, tmp_path: Path) -> None:
    scenario, static_map = _scene(write_scenario, tmp_path)
    focal = scenario.focal_track
    start = focal.position[focal.timesteps < scenario.num_observed][-1]
    k = 3
    prob = np.array([[0.2, 0.5, 0.3]])
    preds = _predictions(scenario, [focal.track_id], prob, k)
    ax = viz.scene_figure(scenario, static_map, preds, _Info()).axes[0]
    modes = [ln for ln in ax.lines if ln.get_zorder() == 7]
    assert len(modes) == k
    # drawn most probable first, in the mode colours, thicker for the likelier mode, from the start
    order = np.argsort(-prob[0])
    for rank, (ln, mode) in enumerate(zip(modes, order)):
        assert ln.get_color() == viz.MODE_COLOURS[rank]
        np.testing.assert_allclose(ln.get_xydata()[0], start[:2])
        np.testing.assert_allclose(ln.get_xydata()[1:], preds.loc[0, mode])
    assert modes[0].get_linewidth() > modes[1].get_linewidth() > modes[2].get_linewidth()
    # the probabilities are in the legend (no overlapping numbers at the endpoints), the ranks at the ends
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert [t for t in legend if t.startswith("mode")] == ["mode 1: p = 0.50", "mode 2: p = 0.30",
                                                             "mode 3: p = 0.20"]  # fmt: skip
    assert [t.get_text() for t in ax.texts] == ["1", "2", "3"]
    assert "pivots, level 1 (1)" in legend and "pivots, level 2 (2)" in legend
    # one marker set per (mode, level): stars for the coarse level, squares for the next
    markers = [ln for ln in ax.lines if ln.get_zorder() == 8]
    assert [ln.get_marker() for ln in markers] == ["*", "s"] * k
    assert [len(ln.get_xdata()) for ln in markers] == [1, 2] * k
    assert "demo" in ax.get_title() and "pivots of 2 levels" in ax.get_title()


def test_scene_draws_every_scored_track_from_its_own_position(write_scenario, tmp_path: Path) -> None:
    scenario, static_map = _scene(write_scenario, tmp_path)
    h = scenario.num_observed
    rows = [scenario.focal_track_id, "2"]
    preds = _predictions(scenario, rows, np.array([[0.2, 0.5, 0.3], [0.6, 0.3, 0.1]]))
    ax = viz.scene_figure(scenario, static_map, preds, _Info()).axes[0]
    modes = [ln for ln in ax.lines if ln.get_zorder() == 7]
    assert len(modes) == 6
    tracks = {t.track_id: t for t in scenario.tracks}
    for row, tid in enumerate(rows):
        start = tracks[tid].position[tracks[tid].timesteps < h][-1, :2]
        for ln in modes[3 * row : 3 * row + 3]:
            np.testing.assert_allclose(ln.get_xydata()[0], start)
    # only the focal row's modes are labelled, ranked and given pivots; the others are thinner
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len([t for t in legend if t.startswith("mode")]) == 3
    assert len(ax.texts) == 3 and len([ln for ln in ax.lines if ln.get_zorder() == 8]) == 3 * 2
    assert max(ln.get_linewidth() for ln in modes[3:]) < min(ln.get_linewidth() for ln in modes[:3])


def test_animation_has_a_frame_per_step_and_writes_a_gif(write_scenario, tmp_path: Path) -> None:
    from PIL import Image

    d = write_scenario(tmp_path / "val", "v1", np.random.default_rng(4))
    scenario = read_scenario(d / "scenario_v1.parquet")
    out = viz.visualize(d, out=tmp_path / "a.gif", animate=True, fps=20)
    assert out == tmp_path / "a.gif"
    with Image.open(out) as gif:
        assert gif.n_frames == scenario.num_timestamps
    # the boxes move: at step 0 and at the last observed step they are drawn at those steps' poses
    fig, frame, steps = viz.scene_animation(scenario, read_map(d / "log_map_archive_v1.json"))
    assert steps == scenario.num_timestamps
    ax = fig.axes[0]
    for step in (0, scenario.num_observed - 1):
        frame(step)
        present = [t for t in scenario.tracks if (t.timesteps == step).any()]
        assert len(_boxes(ax)) == len(present)
        focal = scenario.focal_track
        i = int(np.flatnonzero(focal.timesteps == step)[0])
        focal_box = [b for b in _boxes(ax) if mcolors.to_hex(b.get_edgecolor()) == "#000000"]
        np.testing.assert_allclose(focal_box[0].get_xy()[:4].mean(0), focal.position[i, :2], atol=1e-9)
    assert [ln for ln in _lines(ax, "black") if ln.get_linestyle() == "--"]  # the future from the present


@pytest.mark.parametrize(("name", "flags", "cause"), [
    ("a.png", ["--animate"], "an animation is written as a .gif or .mp4 file"),
    ("a.gif", [], "must be a .png file path"),
    ("a.gif", ["--animate", "--fps", "0"], "must be between 1 and 100"),
])  # fmt: skip
def test_viz_refuses_a_wrong_output_in_one_line(
    write_scenario, tmp_path: Path, capsys: pytest.CaptureFixture, name: str, flags: list, cause: str
) -> None:
    from pctp_sumo.cli import main

    d = write_scenario(tmp_path / "val", "v1", np.random.default_rng(4))
    assert main(["viz", str(d), "--out", str(tmp_path / name), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and cause in err
    assert not (tmp_path / name).exists()
