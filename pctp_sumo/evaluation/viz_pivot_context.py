"""``pctp-sumo viz SCENARIO_DIR --run RUN --pivot-context``: for the focal track's most probable mode,
each per-pivot trajectory query's frame origin (p_0 = the focal position now, then the finest pivots)
with its ``pivot_radius`` circle and the polygons that query attends to, one colour per query.

The polygons are those of the model's own graph (``decoders.pivot_context.pivot_polygon_edges``: the
nearest ``max_neighbors`` within ``pivot_radius``) on the run's own pivots, in the map frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.types import Scenario, StaticMap


@dataclasses.dataclass(frozen=True)
class PivotNeighbourhoods:
    """One mode's queries: frame origins (P, 2) and headings (P,) in the map frame (m, radians), the
    map points of the polygons each query reads (P lists of (n, 2) arrays), and the radius (m)."""

    mode: int
    origins: np.ndarray
    headings: np.ndarray
    polygons: list[list[np.ndarray]]
    radius: float


def pivot_neighbourhoods(run_dir: Path, scenario: Scenario, static_map: StaticMap) -> PivotNeighbourhoods:
    """The focal track's most probable mode's pivot neighbourhoods under the run's model (PctpError if
    the run does not use pivot context)."""
    import torch

    from pctp_sumo.data.batch import Batch
    from pctp_sumo.data.features import build_features
    from pctp_sumo.model.decoders.pivot_context import pivot_frames, pivot_polygon_edges
    from pctp_sumo.training import load_run

    model, info = load_run(run_dir)
    cfg = info.run.model
    if not cfg.pivot_local:
        raise PctpError(
            f"{run_dir}: --pivot-context draws pivot-local context, but this run has "
            f"pivot_context = {cfg.pivot_context!r} (agent-centred for method {cfg.method!r})"
        )
    if scenario.num_observed != info.num_history:
        scenario = dataclasses.replace(scenario, num_observed=info.num_history)
    scene = build_features(scenario, static_map, info.num_history)
    b = Batch.collate([scene], horizon=min(info.horizon, scene.num_future))
    with torch.no_grad():
        pred = model.decoder(b, model.encoder(b))
    focal = int(b.focal_index[0])
    mode = int(pred.pi[focal].argmax())
    finest = pred.pivots[-1][0][focal : focal + 1, mode : mode + 1]  # (1, 1, P, 2) agent frame
    pos, heading = pivot_frames(
        finest, b.agent_position[focal : focal + 1, -1], b.agent_heading[focal : focal + 1, -1]
    )
    src, dst = pivot_polygon_edges(b, pos, b.agent_batch[focal : focal + 1], cfg)
    points = b.point_position.numpy()
    of_polygon = b.point_polygon.numpy()
    polys: list[list[np.ndarray]] = [[] for _ in range(pos.shape[2])]
    for s, d in zip(src.tolist(), dst.tolist()):
        polys[d].append(points[of_polygon == s])
    return PivotNeighbourhoods(mode, pos[0, 0].numpy(), heading[0, 0].numpy(), polys, cfg.pivot_radius)


def draw_pivot_context(ax: plt.Axes, nb: PivotNeighbourhoods) -> tuple[np.ndarray, list]:
    """Draw each query's origin, heading, radius and polygons; returns the points drawn (for the view)
    and one legend handle per query."""
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(nb.origins)))
    drawn, handles = [nb.origins], []
    for i, (xy, theta, polys) in enumerate(zip(nb.origins, nb.headings, nb.polygons)):
        c = colours[i]
        label = "p_0 (now)" if i == 0 else f"pivot {i}"
        ax.add_patch(Circle(xy, nb.radius, fc="none", ec=c, lw=0.8, ls="--", zorder=4))
        for pts in polys:
            ax.plot(pts[:, 0], pts[:, 1], color=c, lw=2.4, alpha=0.8, zorder=4)
            ax.plot(
                [xy[0], pts[:, 0].mean()], [xy[1], pts[:, 1].mean()], color=c, lw=0.5, alpha=0.6, zorder=4
            )
            drawn.append(pts)
        handles += ax.plot(
            *xy, "D", color=c, mec="black", mew=0.6, ms=7, zorder=9, label=f"{label}: {len(polys)} polygons"
        )
        ax.annotate(
            "",
            xy + 4.0 * np.array([np.cos(theta), np.sin(theta)]),
            xy,
            arrowprops={"arrowstyle": "->", "color": c},
            zorder=9,
        )
    return np.concatenate(drawn), handles


def add_pivot_context(fig: plt.Figure, nb: PivotNeighbourhoods) -> None:
    """Draw ``nb`` on the figure's axes, widen the (square) view to hold it, and title the mode."""
    ax = fig.axes[0]
    pts, handles = draw_pivot_context(ax, nb)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    lo = np.minimum(pts.min(0), [x0, y0])
    hi = np.maximum(pts.max(0), [x1, y1])
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_title(
        ax.get_title() + f"\npivot context of the most probable mode (radius {nb.radius:g} m)", fontsize=10
    )
    # a second legend beside the figure's own, which stays
    own = ax.get_legend()
    ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.85, title="pivot queries")
    if own is not None:
        ax.add_artist(own)
