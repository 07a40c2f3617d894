"""Cut a recorded run into AV2 scenarios: windows, ego, focal agents, observation range, categories.

A window is ``history + future`` consecutive steps; windows start every ``stride`` steps of the run.
In each window one vehicle present throughout becomes the ego ``"AV"``; tracks exist only at steps
where they are within ``observation_range`` metres of the AV (as a sensor range). Up to
``focal_per_window`` focal agents are drawn among the objects that stay in range for the whole window
and move at least ``min_focal_displacement`` metres during the future; each (window, focal) pair is
one scenario. Splits are made by run elsewhere, so overlapping windows of one run never feed two
splits.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from pctp_sumo.constants import (
    AV2_FUTURE_STEPS,
    AV2_HISTORY_STEPS,
    BEHAVIOUR_HORIZONS_S,
    MAX_WINDOW_STEPS,
    STEP_HZ,
)
from pctp_sumo.scenarios.categories import DYNAMIC, behaviour, track_category
from pctp_sumo.scenarios.record import RunRecord
from pctp_sumo.scenarios.types import (
    AV_TRACK_ID,
    STEP_NS,
    Behaviour,
    ObjectType,
    Scenario,
    Track,
    TrackCategory,
)

NAMESPACE = uuid.UUID("6f0c4d52-3c1e-4b8e-9a65-2f4e1f1a9c7d")


@dataclass(frozen=True)
class WindowRecipe:
    """How scenarios are cut. Steps are 0.1 s; distances metres; noise is a std in metres."""

    history: int = AV2_HISTORY_STEPS
    future: int = AV2_FUTURE_STEPS
    stride: int = 10
    focal_per_window: int = 2
    observation_range: float = 100.0
    map_radius: float = 100.0
    min_focal_displacement: float = 3.0
    fragment_steps: int = 20
    position_noise: float = 0.0
    focal_types: list[str] = field(default_factory=lambda: ["vehicle", "bus", "motorcyclist", "cyclist"])

    def __post_init__(self) -> None:
        if self.history < 2 or self.future < 1 or self.stride < 1 or self.focal_per_window < 1:
            raise ValueError("window: history >= 2, future >= 1, stride >= 1, focal_per_window >= 1 required")
        for name in ("history", "future", "stride"):
            if getattr(self, name) > MAX_WINDOW_STEPS:
                raise ValueError(
                    f"window: {name} = {getattr(self, name)} steps is beyond the limit of {MAX_WINDOW_STEPS} "
                    f"({MAX_WINDOW_STEPS / STEP_HZ:g} s)"
                )
        if self.observation_range <= 0 or self.map_radius <= 0 or self.position_noise < 0:
            raise ValueError("window: observation_range and map_radius must be > 0, position_noise >= 0")
        bad = [t for t in self.focal_types if t not in {o.value for o in DYNAMIC}]
        if bad or not self.focal_types:
            raise ValueError(f"window: focal_types must be dynamic AV2 types, got {bad or 'none'}")

    @property
    def steps(self) -> int:
        return self.history + self.future


@dataclass(frozen=True)
class ScenarioInfo:
    """What the manifest records about one scenario besides its run."""

    scenario_id: str
    window_start: int
    focal_track_id: str
    focal_behaviour: Behaviour
    focal_object_type: ObjectType
    num_tracks: int
    num_scored: int
    num_unscored: int
    num_fragments: int
    # the label over the first 3, 6, 9, 12 s of the future (constants.BEHAVIOUR_HORIZONS_S); None
    # where the recorded future is shorter
    behaviour_by_horizon: tuple[Behaviour | None, ...] = ()


def _behaviour_until(
    rec: RunRecord, focal: int, pos: np.ndarray, head: np.ndarray, spd: np.ndarray, t0: int, H: int, end: int
) -> Behaviour:
    """The focal's label over its future up to window step ``end`` (exclusive): the same rule as the
    full-future label, on the states and SUMO lane changes of that stretch."""
    lc = (rec.lc_obj == focal) & (rec.lc_step >= t0 + H) & (rec.lc_step < t0 + end)
    order = np.argsort(rec.lc_step[lc])
    return behaviour(pos[:end], head[:end], spd[:end], rec.lc_dir[lc][order], H)


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(lo[i], hi[i])`` for all i, vectorised."""
    n = hi - lo
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.repeat(lo - np.concatenate([[0], np.cumsum(n)[:-1]]), n)
    return starts + np.arange(total)


@dataclass
class _Window:
    t0: int
    av: int
    focals: np.ndarray
    lo: np.ndarray  # per object: first row (in sorted order) inside the window
    hi: np.ndarray


class _Run:
    """A run's states sorted by (object, step), with what every window needs."""

    def __init__(self, rec: RunRecord, recipe: WindowRecipe) -> None:
        self.rec, self.recipe = rec, recipe
        self.K = rec.num_steps + 1
        order = np.lexsort((rec.step, rec.obj))
        self.key = rec.obj[order] * self.K + rec.step[order]
        self.pos, self.head = rec.position[order], rec.heading[order]
        self.vel, self.spd = rec.velocity[order], rec.speed[order]
        self.obj_s, self.step_s = rec.obj[order], rec.step[order]
        self.objs = np.arange(len(rec.object_ids))
        self.is_car = np.array([v == "passenger" for v in rec.object_vclass], dtype=bool)
        self.focal_ok = np.array([t.value in recipe.focal_types for t in rec.object_types], dtype=bool)

    def windows(self, seed: int) -> Iterator[_Window]:
        """Windows with an AV and at least one focal agent; each window draws from its own seeded
        generator, so a window's choice does not depend on how long the run was recorded."""
        rec, recipe, objs, K = self.rec, self.recipe, self.objs, self.K
        T, H = recipe.steps, recipe.history
        if len(objs) == 0 or rec.num_steps < T:
            return
        for t0 in range(0, rec.num_steps - T + 1, recipe.stride):
            rng = np.random.default_rng([seed, t0])
            lo = np.searchsorted(self.key, objs * K + t0)
            hi = np.searchsorted(self.key, objs * K + t0 + T)
            count = hi - lo
            av_cands = np.flatnonzero((count == T) & self.is_car)
            if len(av_cands) == 0:
                continue
            av = int(rng.choice(av_cands))
            full = np.flatnonzero((count == T) & self.focal_ok & (objs != av))
            # a fully present object's window rows are one block of T rows from lo
            shift = np.linalg.norm(self.pos[hi[full] - 1] - self.pos[lo[full] + H - 1], axis=1)
            full = full[shift >= recipe.min_focal_displacement]
            if len(full) == 0:
                continue
            av_pos = self.pos[lo[av] : hi[av]]
            block = self.pos[lo[full][:, None] + np.arange(T)]  # (F, T, 2)
            in_range = (((block - av_pos) ** 2).sum(axis=2) <= recipe.observation_range**2).all(axis=1)
            cands = full[in_range]
            if len(cands) == 0:
                continue
            focals = rng.choice(cands, size=min(recipe.focal_per_window, len(cands)), replace=False)
            yield _Window(t0, av, np.sort(focals), lo, hi)


class PreparedRun:
    """A record with its windows chosen: what counting and cutting share (computed once)."""

    def __init__(self, rec: RunRecord, recipe: WindowRecipe, seed: int) -> None:
        self.rec, self.recipe, self.seed = rec, recipe, seed
        self.run = _Run(rec, recipe)
        self.windows = list(self.run.windows(seed))
        self.count = sum(len(w.focals) for w in self.windows)


def count_scenarios(rec: RunRecord, recipe: WindowRecipe, seed: int) -> int:
    """How many scenarios ``cut_scenarios`` would yield from ``rec`` with no quota."""
    return PreparedRun(rec, recipe, seed).count


def cut_scenarios(
    rec: RunRecord,
    recipe: WindowRecipe,
    id_prefix: str,
    city: str,
    seed: int,
    quota: int,
    prepared: PreparedRun | None = None,
) -> Iterator[tuple[Scenario, np.ndarray, ScenarioInfo]]:
    """Yield up to ``quota`` (scenario, the ego's positions for the map crop, info), in a deterministic
    order.

    ``id_prefix`` makes scenario ids unique across the dataset (uuid5 of prefix/window/focal); the
    start timestamp is the simulation time of the window's first step. ``prepared`` (for this very
    ``rec``, recipe and seed) skips choosing the windows again.
    """
    T, H = recipe.steps, recipe.history
    if prepared is None or prepared.rec is not rec:
        prepared = PreparedRun(rec, recipe, seed)
    run = prepared.run
    pos, head, vel, spd, step_s = run.pos, run.head, run.vel, run.spd, run.step_s
    types = rec.object_types
    made = 0
    for w in prepared.windows:
        t0, av, focals, lo, hi = w.t0, w.av, w.focals, w.lo, w.hi
        present = np.flatnonzero(hi > lo)
        rows = _ranges(lo[present], hi[present])
        row_obj = run.obj_s[rows]
        av_pos = pos[lo[av] : hi[av]]
        inr = ((pos[rows] - av_pos[step_s[rows] - t0]) ** 2).sum(axis=1) <= recipe.observation_range**2
        # context tracks are shared by every focal agent of this window: cut them once, as views
        keep = rows[inr]
        kobj = row_obj[inr]
        k_pos, k_head, k_vel, k_step = pos[keep], head[keep], vel[keep], step_s[keep] - t0
        starts = np.concatenate([[0], np.flatnonzero(np.diff(kobj)) + 1])
        ends = np.concatenate([starts[1:], [len(keep)]])
        group_obj = kobj[starts].tolist()
        base_cat = [
            TrackCategory.UNSCORED_TRACK
            if o == av
            else track_category(k_step[a:b], types[o], H, T, recipe.fragment_steps)
            for o, a, b in zip(group_obj, starts.tolist(), ends.tolist())
        ]
        for focal in sorted(int(f) for f in focals):
            if made >= quota:
                return
            sid = str(uuid.uuid5(NAMESPACE, f"{id_prefix}/{t0}/{focal}"))
            noise_rng = np.random.default_rng([seed, t0, focal]) if recipe.position_noise > 0 else None
            tracks: list[Track] = []
            counts = {
                TrackCategory.SCORED_TRACK: 0,
                TrackCategory.UNSCORED_TRACK: 0,
                TrackCategory.TRACK_FRAGMENT: 0,
            }
            for o, a, b, cat in zip(group_obj, starts.tolist(), ends.tolist(), base_cat):
                if o == av:
                    tid = AV_TRACK_ID
                elif o == focal:
                    tid, cat = str(o), TrackCategory.FOCAL_TRACK
                else:
                    tid = str(o)
                    counts[cat] += 1
                p = k_pos[a:b]
                if noise_rng is not None:
                    p = p + noise_rng.normal(0.0, recipe.position_noise, p.shape)
                tracks.append(Track(tid, types[o], cat, k_step[a:b], p, k_head[a:b], k_vel[a:b]))
            fr = slice(lo[focal], hi[focal])
            lc = (rec.lc_obj == focal) & (rec.lc_step >= t0 + H) & (rec.lc_step < t0 + T)
            label = behaviour(pos[fr], head[fr], spd[fr], rec.lc_dir[lc][np.argsort(rec.lc_step[lc])], H)
            by_horizon = tuple(
                _behaviour_until(rec, focal, pos[fr], head[fr], spd[fr], t0, H, H + s * STEP_HZ)
                if H + s * STEP_HZ <= T
                else None
                for s in BEHAVIOUR_HORIZONS_S
            )
            scenario = Scenario(
                scenario_id=sid, tracks=tracks, focal_track_id=str(focal), city_name=city,
                start_timestamp_ns=rec.first_step_ns + t0 * STEP_NS, num_timestamps=T, num_observed=H,
            )  # fmt: skip
            info = ScenarioInfo(
                sid, t0, str(focal), label, types[focal], len(tracks),
                counts[TrackCategory.SCORED_TRACK], counts[TrackCategory.UNSCORED_TRACK],
                counts[TrackCategory.TRACK_FRAGMENT], by_horizon,
            )  # fmt: skip
            made += 1
            yield scenario, av_pos, info
