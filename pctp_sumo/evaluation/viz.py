"""``pctp-sumo viz SCENARIO_DIR [--run RUN]``: one scenario as a PNG, or as a GIF/MP4 over its steps.

Drawn in the scenario's map frame (metres): drivable areas (grey), lane boundaries, crosswalks
(hatched); every track present at the drawn step as an **oriented box coloured by its object type**
(AV2 stores no box sizes, so each type is drawn at a nominal size, ``TYPE_STYLES``), its observed
history as a thin line of the same colour; the ego ``AV`` in teal; the focal track's box outlined in
black, its history orange and its ground-truth future black and dashed. With a run: its K predicted
futures for the focal track (or, with ``all_scored``, every scored track), line width growing with the
mode's probability, each mode's probability in the legend and its rank at its endpoint, and the
predicted pivots of each level (coarse → fine: stars, squares, dots) in the mode's colour.

Styles: history solid and thin, ground truth dashed black, predicted modes solid and coloured in
``MODE_COLOURS``, which holds none of the type colours nor the focal orange.

Predictions go through the trainer's own ``collect_predictions`` on this one scene, so they are exactly
what ``pctp-sumo eval`` scores.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from pctp_sumo.constants import STEP_HZ, map_file, scenario_file  # noqa: E402
from pctp_sumo.errors import PctpError  # noqa: E402
from pctp_sumo.fileio import atomic_path, writable_file  # noqa: E402
from pctp_sumo.scenarios.types import AV_TRACK_ID, ObjectType, Scenario, StaticMap, Track  # noqa: E402


@dataclass(frozen=True)
class TypeStyle:
    """How one object type is drawn: its colour and its nominal box (metres; AV2 stores no sizes)."""

    colour: str
    length_m: float
    width_m: float


TYPE_STYLES: Final[dict[ObjectType, TypeStyle]] = {
    ObjectType.VEHICLE: TypeStyle("#4c72b0", 4.5, 1.9),
    ObjectType.BUS: TypeStyle("#8172b3", 12.0, 2.5),
    ObjectType.MOTORCYCLIST: TypeStyle("#937860", 2.2, 0.8),
    ObjectType.CYCLIST: TypeStyle("#55a868", 1.8, 0.6),
    ObjectType.RIDERLESS_BICYCLE: TypeStyle("#8fc79a", 1.8, 0.6),
    ObjectType.PEDESTRIAN: TypeStyle("#c44e52", 0.7, 0.7),
    ObjectType.STATIC: TypeStyle("#8c8c8c", 4.5, 1.9),
    ObjectType.BACKGROUND: TypeStyle("#b5b5b5", 1.0, 1.0),
    ObjectType.CONSTRUCTION: TypeStyle("#ccb974", 1.0, 1.0),
    ObjectType.UNKNOWN: TypeStyle("#b5b5b5", 1.0, 1.0),
}
AV_COLOUR: Final = "teal"
FOCAL_HISTORY_COLOUR: Final = "tab:orange"
GROUND_TRUTH_COLOUR: Final = "black"
# Bold, saturated and distinct from every type colour, the teal ego and the orange focal history.
MODE_COLOURS: Final = ("#e41a1c", "#984ea3", "#ff7f00", "#00c2c7", "#f781bf", "#a6d854", "#ffd92f", "#1b9e77")
PIVOT_MARKERS: Final = ("*", "s", "o", "^", "D")
VIEW_MARGIN_M: Final = 12.0
MIN_VIEW_HALF_M: Final = 25.0
# An animation plays at the scenario's own rate unless told otherwise.
ANIMATION_FPS: Final = STEP_HZ
ANIMATION_SUFFIXES: Final = (".gif", ".mp4")


def scenario_files(scenario_dir: Path) -> tuple[str, Path, Path]:
    """(scenario id, Parquet path, map path) of a ``<split>/<id>/`` folder; PctpError if incomplete."""
    scenario_dir = Path(scenario_dir)
    sid = scenario_dir.name
    parquet, map_json = scenario_dir / scenario_file(sid), scenario_dir / map_file(sid)
    for p in (parquet, map_json):
        if not p.is_file():
            raise PctpError(f"{p}: missing; SCENARIO_DIR must be a <split>/<scenario_id>/ folder")
    return sid, parquet, map_json


def _predict(run_dir: Path, scenario: Scenario, static_map: StaticMap, all_scored: bool, device: str):
    """The run's map-frame predictions for the focal (or every scored) track of ``scenario``, made
    on ``device`` (cpu, cuda[:N], or auto: cuda where available)."""
    from dataclasses import replace

    from pctp_sumo.data.features import build_features
    from pctp_sumo.training import load_run
    from pctp_sumo.training.device import resolve_device
    from pctp_sumo.training.predict import collect_predictions

    device = resolve_device(device)[0]
    model, info = load_run(run_dir, device=device)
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
    preds = collect_predictions(model, [scene], horizon, all_scored=all_scored, device=device)
    return preds.to_map_frame(), info


def box_corners(centre: np.ndarray, heading: float, length_m: float, width_m: float) -> np.ndarray:
    """The (4, 2) corners of a box centred at ``centre`` (map frame, metres) whose length lies along
    ``heading`` (radians CCW from +x): front-left, front-right, rear-right, rear-left."""
    c, s = np.cos(heading), np.sin(heading)
    forward, left = np.array([c, s]) * length_m / 2, np.array([-s, c]) * width_m / 2
    centre = np.asarray(centre, np.float64)[:2]
    return np.stack([centre + forward + left, centre + forward - left, centre - forward - left,
                     centre - forward + left])  # fmt: skip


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


def track_colour(track: Track) -> str:
    return AV_COLOUR if track.track_id == AV_TRACK_ID else TYPE_STYLES[track.object_type].colour


def draw_agents(ax: plt.Axes, scenario: Scenario, step: int) -> list:
    """Every track observed at ``step`` as an oriented box in its type's colour (the focal one
    outlined in black); returns the patches (an animation removes them for the next frame)."""
    patches = []
    for track in scenario.tracks:
        at = np.flatnonzero(track.timesteps == step)
        if not len(at):
            continue
        i = int(at[0])
        style = TYPE_STYLES[track.object_type]
        corners = box_corners(track.position[i], float(track.heading[i]), style.length_m, style.width_m)
        focal = track.track_id == scenario.focal_track_id
        patch = Polygon(corners, closed=True, fc=track_colour(track), alpha=0.9,
                        ec="black" if focal else "white", lw=1.6 if focal else 0.5, zorder=6)  # fmt: skip
        ax.add_patch(patch)
        patches.append(patch)
    return patches


def draw_histories(ax: plt.Axes, scenario: Scenario, upto: int) -> tuple[list, np.ndarray]:
    """Each track's states before ``upto`` (exclusive) as a line: the focal one thick and orange, the
    others thin in their type's colour. Returns the lines and the focal points drawn."""
    lines, focal_pts = [], np.zeros((0, 2))
    for track in scenario.tracks:
        xy = track.position[track.timesteps < upto]
        if len(xy) == 0:
            continue
        if track.track_id == scenario.focal_track_id:
            (ln,) = ax.plot(xy[:, 0], xy[:, 1], color=FOCAL_HISTORY_COLOUR, lw=2.2, zorder=5)
            focal_pts = xy
        else:
            (ln,) = ax.plot(xy[:, 0], xy[:, 1], color=track_colour(track), lw=1.0, alpha=0.6, zorder=3)
        lines.append(ln)
    return lines, focal_pts


def draw_ground_truth(ax: plt.Axes, scenario: Scenario, horizon: int | None) -> np.ndarray:
    """The focal track's future from its last observed state on (``horizon`` steps, or all)."""
    focal, h = scenario.focal_track, scenario.num_observed
    end = h + horizon if horizon is not None else np.inf
    gt = focal.position[(focal.timesteps >= h - 1) & (focal.timesteps < end)]
    ax.plot(gt[:, 0], gt[:, 1], color=GROUND_TRUTH_COLOUR, lw=1.8, ls="--", zorder=10)
    if len(gt) > 1:
        ax.plot(*gt[-1], "x", color=GROUND_TRUTH_COLOUR, ms=7, mew=2, zorder=10)
    return gt


def draw_predictions(ax: plt.Axes, preds, row: int, start: np.ndarray, focal: bool) -> np.ndarray:
    """The K futures of row ``row`` of map-frame ``preds``, drawn from ``start`` (the track's position at
    the last observed step), most probable first. The focal row (``focal``) also gets each level's
    pivots, each mode's probability in the legend and its rank at its endpoint; other rows are drawn
    thinner, without pivots, so that the focal agent's prediction stays readable."""
    loc, prob = preds.loc[row], preds.prob[row]
    order = np.argsort(-prob, kind="stable")
    p_max = float(prob.max())
    for rank, k in enumerate(order):
        colour = MODE_COLOURS[rank % len(MODE_COLOURS)]
        w = (0.3 + 0.7 * float(prob[k]) / p_max) * (1.0 if focal else 0.4)
        line = np.concatenate([start[None, :2], loc[k]])
        label = f"mode {rank + 1}: p = {prob[k]:.2f}" if focal else None
        ax.plot(line[:, 0], line[:, 1], color=colour, lw=0.8 + 2.2 * w, alpha=0.35 + 0.6 * w, zorder=7,
                label=label)  # fmt: skip
        if not focal:
            continue
        ax.annotate(str(rank + 1), loc[k, -1], xytext=(2, 2), textcoords="offset points", fontsize=7,
                    color=colour, fontweight="bold", zorder=9)  # fmt: skip
        for level, piv in enumerate(preds.pivots or []):
            marker = PIVOT_MARKERS[min(level, len(PIVOT_MARKERS) - 1)]
            size = max(9 - 2.5 * level, 3.5)
            ax.plot(*piv[row, k].T, marker, color=colour, mec="black", mew=0.4, ms=size, zorder=8)
    return loc.reshape(-1, 2)


def _legend(ax: plt.Axes, scenario: Scenario, preds) -> None:
    """One legend: the styles (history, ground truth), the types present, the modes with their
    probabilities and the pivot levels."""
    present = {t.object_type for t in scenario.tracks}
    handles = [
        Line2D([], [], color=FOCAL_HISTORY_COLOUR, lw=2.2, label="focal history"),
        Line2D([], [], color=GROUND_TRUTH_COLOUR, lw=1.8, ls="--", label="ground-truth future"),
        Line2D([], [], color=AV_COLOUR, marker="s", ls="none", label="AV (ego)"),
    ]
    handles += [Line2D([], [], color=TYPE_STYLES[t].colour, marker="s", ls="none", label=t.value)
                for t in TYPE_STYLES if t in present]  # fmt: skip
    h, labels = ax.get_legend_handles_labels()
    handles += [hd for hd, lab in zip(h, labels) if lab.startswith("mode ")]
    for level, piv in enumerate((preds.pivots or []) if preds is not None else []):
        marker = PIVOT_MARKERS[min(level, len(PIVOT_MARKERS) - 1)]
        label = f"pivots, level {level + 1} ({piv.shape[2]})"
        handles.append(Line2D([], [], color="white", marker=marker, mec="black", ls="none", label=label))
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85)


def _frame_view(ax: plt.Axes, pts: list[np.ndarray]) -> None:
    pts = np.concatenate([p[:, :2] for p in pts if len(p)])
    centre = (pts.min(0) + pts.max(0)) / 2
    half = max(MIN_VIEW_HALF_M, float((pts.max(0) - pts.min(0)).max()) / 2 + VIEW_MARGIN_M)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, map frame)")
    ax.set_ylabel("y (m)")


def _title(scenario: Scenario, preds, info) -> str:
    title = f"scenario {scenario.scenario_id}"
    if preds is not None:
        levels = len(preds.pivots or [])
        title += (f"\n{info.run_dir.name}: {info.method}, {preds.loc.shape[1]} modes, "
                  f"{info.horizon / STEP_HZ:g} s")  # fmt: skip
        title += f", pivots of {levels} levels" if levels else ""
    return title


def _draw_all_predictions(ax: plt.Axes, scenario: Scenario, preds) -> list[np.ndarray]:
    """Every row of ``preds`` from its track's last observed position; returns the focal row's points."""
    tracks = {t.track_id: t for t in scenario.tracks}
    h, pts = scenario.num_observed, []
    for row, tid in enumerate(preds.track_ids):
        track = tracks[tid]
        start = track.position[track.timesteps < h][-1]
        focal = tid == scenario.focal_track_id
        drawn = draw_predictions(ax, preds, row, start, focal)
        if focal:  # the view frames the focal agent's prediction, not every scored one's
            pts.append(drawn)
    return pts


def scene_figure(scenario: Scenario, static_map: StaticMap, preds=None, info=None) -> plt.Figure:
    """The figure of ``scenario`` at its last observed step (and, with map-frame ``preds`` and the run's
    ``RunInfo``, the predicted futures and pivots), framed on the focal track and the predictions."""
    horizon = None if info is None else info.horizon
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_map(ax, static_map)
    _, focal_pts = draw_histories(ax, scenario, scenario.num_observed)
    draw_agents(ax, scenario, scenario.num_observed - 1)
    pts = [focal_pts, draw_ground_truth(ax, scenario, horizon)]
    if preds is not None:
        pts += _draw_all_predictions(ax, scenario, preds)
    _frame_view(ax, pts)
    ax.set_title(_title(scenario, preds, info), fontsize=10)
    _legend(ax, scenario, preds)
    return fig


def scene_animation(
    scenario: Scenario, static_map: StaticMap, preds=None, info=None
) -> tuple[plt.Figure, Callable[[int], list], int]:
    """The scenario over all its steps: the figure, the function that draws step ``t`` into it, and
    the number of steps. Boxes move and histories grow; the ground truth and the predictions appear
    from the last observed step on. One frame per step (0.1 s)."""
    horizon = None if info is None else info.horizon
    h = scenario.num_observed
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_map(ax, static_map)
    focal = scenario.focal_track
    end = scenario.num_timestamps if horizon is None else min(scenario.num_timestamps, h + horizon)
    view = [focal.position[focal.timesteps < end]]
    if preds is not None:
        view.append(preds.loc.reshape(-1, 2))
    _frame_view(ax, view)
    _legend(ax, scenario, None)
    future: list = []
    ax.set_title(_title(scenario, preds, info), fontsize=10)
    step_text = ax.text(0.02, 0.97, "", transform=ax.transAxes, fontsize=9, va="top", zorder=20)
    dynamic: list = []

    def frame(step: int) -> list:
        for artist in dynamic:
            artist.remove()
        dynamic.clear()
        lines, _ = draw_histories(ax, scenario, step + 1)
        dynamic.extend(lines)
        dynamic.extend(draw_agents(ax, scenario, step))
        if step == h - 1 and not future:  # the present: what the model sees ends here
            before = set(ax.lines) | set(ax.texts)
            draw_ground_truth(ax, scenario, horizon)
            if preds is not None:
                _draw_all_predictions(ax, scenario, preds)
            future.extend([a for a in (*ax.lines, *ax.texts) if a not in before])
            _legend(ax, scenario, preds)
        phase = "observed" if step < h else "future"
        step_text.set_text(f"t = {(step - (h - 1)) / STEP_HZ:+.1f} s ({phase})")
        return [*dynamic, *future, step_text]

    return fig, frame, end


def _check_out(out: Path, animate: bool) -> None:
    if animate:
        if out.suffix.lower() not in ANIMATION_SUFFIXES:
            raise PctpError(f"--out {out}: an animation is written as a .gif or .mp4 file")
        if out.suffix.lower() == ".mp4" and not animation.writers.is_available("ffmpeg"):
            raise PctpError(f"--out {out}: writing MP4 needs ffmpeg on the PATH; write a .gif instead")
    elif out.suffix.lower() != ".png" and not out.is_dir():
        raise PctpError(f"--out {out}: must be a .png file path")
    writable_file(out, "animation" if animate else "picture")


def visualize(
    scenario_dir: str | Path,
    run_dir: str | Path | None = None,
    out: str | Path | None = None,
    *,
    all_scored: bool = False,
    animate: bool = False,
    fps: int = ANIMATION_FPS,
    device: str = "auto",
    pivot_context: bool = False,
) -> Path:
    """Draw the scenario (and the run's predictions) to ``out``: a PNG at the last observed step (default
    ``<scenario_id>.png``), or with ``animate`` a GIF/MP4 over every step (default ``<scenario_id>.gif``).
    ``all_scored``: the predictions of every scored track, not only the focal one; ``device``: where
    the model predicts (cpu, cuda[:N], or auto: cuda where available); ``pivot_context``: also the
    polygons each pivot query of the focal track's top mode reads (``viz_pivot_context``, on the CPU)."""
    from pctp_sumo.data.reader import read_map, read_scenario

    sid, parquet, map_json = scenario_files(Path(scenario_dir))
    out = Path(out) if out is not None else Path(f"{sid}.{'gif' if animate else 'png'}")
    if fps < 1 or fps > 100:
        raise PctpError(f"--fps {fps}: must be between 1 and 100 frames per second")
    _check_out(out, animate)
    if pivot_context and (run_dir is None or animate):
        raise PctpError(
            "--pivot-context draws a run's pivot neighbourhoods in a picture: give --run RUN, no --animate"
        )
    scenario, static_map = read_scenario(parquet), read_map(map_json)
    preds, info = (
        (None, None) if run_dir is None else _predict(Path(run_dir), scenario, static_map, all_scored, device)
    )
    if animate:
        fig, frame, steps = scene_animation(scenario, static_map, preds, info)
        anim = animation.FuncAnimation(fig, frame, frames=range(steps), interval=1000 / fps)
    else:
        fig = scene_figure(scenario, static_map, preds, info)
        if pivot_context:
            from pctp_sumo.evaluation.viz_pivot_context import add_pivot_context, pivot_neighbourhoods

            add_pivot_context(fig, pivot_neighbourhoods(Path(run_dir), scenario, static_map))
    try:
        with atomic_path(out, keep_suffix=True) as tmp:
            if animate:
                writer = animation.PillowWriter(fps=fps) if out.suffix.lower() == ".gif" else \
                    animation.FFMpegWriter(fps=fps)  # fmt: skip
                anim.save(tmp, writer=writer, dpi=80)
            else:
                fig.savefig(tmp, dpi=120, bbox_inches="tight", metadata={"Software": None})
    except OSError as e:
        raise PctpError(f"{out}: cannot write the {'animation' if animate else 'picture'}: "
                        f"{e.strerror or e}") from None  # fmt: skip
    finally:
        plt.close(fig)
    return out
