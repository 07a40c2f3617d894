"""``pctp-sumo viz SCENARIO_DIR [--run RUN]``: one scenario as a PNG, in the style of the paper's Fig. 4.

Drawn in the scenario's map frame (metres): drivable areas (grey), lane boundaries, crosswalks
(hatched), every track's observed history (the ego ``AV`` teal, others blue), the focal track's history
(orange) and ground-truth future (black, dashed). With a run: its K predicted futures for the focal
track, line width and opacity growing with the mode's probability (written at the endpoint), and the
predicted pivots of each level (coarse → fine: stars, squares, dots) in the mode's colour.

Predictions go through the trainer's own ``collect_predictions`` on this one scene, so they are exactly
what ``pctp-sumo eval`` scores.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from pctp_sumo.constants import STEP_HZ, map_file, scenario_file  # noqa: E402
from pctp_sumo.errors import PctpError  # noqa: E402
from pctp_sumo.fileio import atomic_path, writable_file  # noqa: E402
from pctp_sumo.scenarios.types import AV_TRACK_ID, Scenario, StaticMap  # noqa: E402

PIVOT_MARKERS = ("*", "s", "o", "^", "D")
MODE_COLOURS = plt.get_cmap("tab10").colors
VIEW_MARGIN_M = 12.0
MIN_VIEW_HALF_M = 25.0


def scenario_files(scenario_dir: Path) -> tuple[str, Path, Path]:
    """(scenario id, Parquet path, map path) of a ``<split>/<id>/`` folder; PctpError if incomplete."""
    scenario_dir = Path(scenario_dir)
    sid = scenario_dir.name
    parquet, map_json = scenario_dir / scenario_file(sid), scenario_dir / map_file(sid)
    for p in (parquet, map_json):
        if not p.is_file():
            raise PctpError(f"{p}: missing; SCENARIO_DIR must be a <split>/<scenario_id>/ folder")
    return sid, parquet, map_json


def _predict_one(run_dir: Path, scenario: Scenario, static_map: StaticMap):
    """The run's map-frame predictions for the focal track of ``scenario`` (a one-row Predictions)."""
    from dataclasses import replace

    from pctp_sumo.data.features import build_features
    from pctp_sumo.training import load_run
    from pctp_sumo.training.predict import collect_predictions

    model, info = load_run(run_dir)
    horizon, num_history = info.horizon, info.num_history
    if scenario.num_observed != num_history:
        scenario = replace(scenario, num_observed=num_history)
    scene = build_features(scenario, static_map, num_history)
    pad = horizon - scene.num_future
    if pad > 0:  # a scenario without (enough) recorded future: predict anyway, nothing to compare
        n = len(scene.track_ids)
        scene = replace(
            scene,
            target=np.concatenate([scene.target, np.zeros((n, pad, 2), np.float32)], 1),
            target_valid=np.concatenate([scene.target_valid, np.zeros((n, pad), bool)], 1),
        )
    return collect_predictions(model, [scene], horizon).to_map_frame(), info


def draw_map(ax: plt.Axes, static_map: StaticMap) -> None:
    for area in static_map.drivable_areas.values():
        ax.add_patch(Polygon(area.boundary[:, :2], closed=True, fc="#e6e6e6", ec="none", zorder=0))
    for xing in static_map.pedestrian_crossings.values():
        ring = np.concatenate([xing.edge1[:, :2], xing.edge2[::-1, :2]])
        ax.add_patch(Polygon(ring, closed=True, fc="none", ec="#b0b0b0", hatch="////", lw=0.5, zorder=1))
    for lane in static_map.lane_segments.values():
        for line in (lane.left_boundary, lane.right_boundary):
            ax.plot(line[:, 0], line[:, 1], color="#9a9a9a", lw=0.6, zorder=1)
        ax.plot(lane.centerline[:, 0], lane.centerline[:, 1], color="#d0d0d0", lw=0.4, ls=":", zorder=1)


def draw_tracks(ax: plt.Axes, scenario: Scenario, horizon: int | None) -> np.ndarray:
    """Histories of every track and the focal future; returns the focal points drawn (for the view)."""
    h = scenario.num_observed
    focal_pts = []
    for track in scenario.tracks:
        obs = track.timesteps < h
        if not obs.any():
            continue
        xy = track.position[obs]
        if track.track_id == scenario.focal_track_id:
            ax.plot(xy[:, 0], xy[:, 1], color="tab:orange", lw=2.2, zorder=5, label="focal history")
            ax.plot(*xy[-1], "o", color="tab:orange", ms=6, zorder=6)
            end = h + horizon if horizon is not None else np.inf
            fut = (track.timesteps >= h - 1) & (track.timesteps < end)
            gt = track.position[fut]
            # above the predictions, which often cover it
            ax.plot(
                gt[:, 0], gt[:, 1], color="black", lw=1.8, ls="--", zorder=10, label="ground-truth future"
            )
            if len(gt) > 1:
                ax.plot(*gt[-1], "x", color="black", ms=7, mew=2, zorder=10)
            focal_pts += [xy, gt]
        else:
            colour = "teal" if track.track_id == AV_TRACK_ID else "tab:blue"
            if track.timesteps[obs][-1] == h - 1:  # present now: a marker where it is
                ax.plot(*xy[-1], "o", color=colour, ms=3.5, zorder=3)
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.0, alpha=0.6, zorder=3)
    return np.concatenate(focal_pts) if focal_pts else np.zeros((0, 2))


def draw_predictions(ax: plt.Axes, preds, start: np.ndarray) -> np.ndarray:
    """The K futures of row 0 of map-frame ``preds`` (drawn from ``start``, the focal position at the
    last observed step), their probabilities and each level's pivots."""
    loc, prob = preds.loc[0], preds.prob[0]
    order = np.argsort(-prob, kind="stable")
    p_max = float(prob.max())
    for rank, k in enumerate(order):
        colour = MODE_COLOURS[rank % len(MODE_COLOURS)]
        w = 0.3 + 0.7 * float(prob[k]) / p_max
        line = np.concatenate([start[None], loc[k]])
        style = {"color": colour, "lw": 0.8 + 2.2 * w, "alpha": 0.35 + 0.6 * w, "zorder": 7}
        ax.plot(
            line[:, 0], line[:, 1], label="predicted futures (p at the end)" if rank == 0 else None, **style
        )
        ax.annotate(
            f"{prob[k]:.2f}", loc[k, -1], xytext=(3, 3), textcoords="offset points", fontsize=7, color=colour
        )
        for level, piv in enumerate(preds.pivots or []):
            marker = PIVOT_MARKERS[min(level, len(PIVOT_MARKERS) - 1)]
            size = max(9 - 2.5 * level, 3.5)
            label = f"pivots, level {level + 1} ({piv.shape[2]})" if rank == 0 else None
            ax.plot(*piv[0, k].T, marker, color=colour, mec="black", mew=0.4, ms=size, zorder=8, label=label)
    return loc.reshape(-1, 2)


def scene_figure(scenario: Scenario, static_map: StaticMap, preds=None, info=None) -> plt.Figure:
    """The figure of ``scenario`` (and, with map-frame ``preds`` of its focal track and the run's
    ``RunInfo``, the predicted futures and pivots), framed on the focal track and the predictions."""
    horizon = None if info is None else info.horizon
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_map(ax, static_map)
    pts = [draw_tracks(ax, scenario, horizon)]
    title = f"scenario {scenario.scenario_id}"
    if preds is not None:
        focal = scenario.focal_track
        start = focal.position[focal.timesteps < scenario.num_observed][-1]
        pts.append(draw_predictions(ax, preds, start))
        levels = len(preds.pivots or [])
        title += f"\n{info.run_dir.name}: {info.method}, {preds.loc.shape[1]} modes, {horizon / STEP_HZ:g} s"
        title += f", pivots of {levels} levels" if levels else ""
    pts = np.concatenate([p for p in pts if len(p)])
    centre = (pts.min(0) + pts.max(0)) / 2
    half = max(MIN_VIEW_HALF_M, float((pts.max(0) - pts.min(0)).max()) / 2 + VIEW_MARGIN_M)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper right", fontsize=8)
    return fig


def visualize(
    scenario_dir: str | Path, run_dir: str | Path | None = None, out: str | Path | None = None
) -> Path:
    """Draw the scenario (and the run's predictions) to ``out`` (default ``<scenario_id>.png``)."""
    from pctp_sumo.data.reader import read_map, read_scenario

    sid, parquet, map_json = scenario_files(Path(scenario_dir))
    out = Path(out) if out is not None else Path(f"{sid}.png")
    if out.suffix.lower() != ".png" and not out.is_dir():
        raise PctpError(f"--out {out}: must be a .png file path")
    writable_file(out, "picture")
    scenario, static_map = read_scenario(parquet), read_map(map_json)
    preds, info = (None, None) if run_dir is None else _predict_one(Path(run_dir), scenario, static_map)
    fig = scene_figure(scenario, static_map, preds, info)
    try:
        with atomic_path(out, keep_suffix=True) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", metadata={"Software": None})
    except OSError as e:
        raise PctpError(f"{out}: cannot write the picture: {e.strerror or e}") from None
    finally:
        plt.close(fig)
    return out
