"""``pctp-sumo stats DATA``: a datasheet of a dataset in the AV2 layout (ours or real AV2).

It sits above ``scenarios`` and ``data``: it reads every scenario of every split through the reader
training uses (``data.reader``), and writes
``datasheet.md`` with PNG histograms: tracks per scene, object-type and category mix, speed /
acceleration / yaw rate per type, the focal agents' behaviour mix (turns at each horizon), lane
segments and crosswalks per scene, the constant-velocity FDE at 3/6/9/12 s, and the count of
physically impossible steps. AV2 reference figures stand beside ours where they are known.

**Impossible step** (between two consecutive observed steps of one track, 0.1 s apart): the box moves
more than ``EXCESS_M`` = 1 m beyond what its reported speed allows (``|Δp| > 0.1 s · max(|v_t|,
|v_t+1|) + 1 m``), or its heading turns more than ``TURN_RAD`` = 0.4 rad while it moves faster than
1 m/s (``max(|v_t|, |v_t+1|) > 1``). Real AV2 tracks, tracker noise included, stay far inside both:
the worst excess measured on real AV2 data was 0.53 m and the worst heading change 0.05 rad.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np
import orjson

from pctp_sumo.constants import AV2_HISTORY_STEPS, BEHAVIOUR_HORIZONS_S, DATASET_INFO_FILE, SPLITS
from pctp_sumo.data.manifest import read_manifest
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import check_owned_dir, replace_owned_dir
from pctp_sumo.scenarios.independence import SplitIndependence, independence_lines, split_independence
from pctp_sumo.scenarios.manifest import behaviour_column
from pctp_sumo.scenarios.types import STEP_HZ, Scenario, Track, TrackCategory
from pctp_sumo.sim.networks import network_source

EXCESS_M = 1.0
TURN_RAD = 0.4
MOVING_MS = 1.0
HORIZONS_S = BEHAVIOUR_HORIZONS_S

#: Figures of the real AV2 sample scenario in av2-api's test data (cited as figures only) and of
#: AV2's release; None where no figure is known.
AV2_REFERENCE = {
    "tracks per scene": "58 (sample scenario)",
    "lane segments per scene": "71 (sample scenario: 34 vehicle, 37 bike; 32 in intersections)",
    "crosswalks per scene": "6 (sample scenario)",
    "object types": "32 vehicle, 12 pedestrian, 8 static, 4 riderless_bicycle, 2 background (sample)",
    "impossible steps": "0 (worst excess 0.53 m, worst heading change 0.05 rad on real AV2 tracks)",
    "steps": "110 (5 s history + 6 s future at 10 Hz)",
}


def impossible_steps(track: Track) -> tuple[int, int]:
    """(position violations, heading violations) between consecutive steps of ``track``."""
    t = np.asarray(track.timesteps)
    if len(t) < 2:
        return 0, 0
    nxt = np.flatnonzero(np.diff(t) == 1)
    if len(nxt) == 0:
        return 0, 0
    spd = np.linalg.norm(track.velocity, axis=1)
    vmax = np.maximum(spd[nxt], spd[nxt + 1])
    step = np.linalg.norm(track.position[nxt + 1] - track.position[nxt], axis=1)
    jump = step > vmax / STEP_HZ + EXCESS_M
    dh = np.abs((track.heading[nxt + 1] - track.heading[nxt] + np.pi) % (2 * np.pi) - np.pi)
    turn = (dh > TURN_RAD) & (vmax > MOVING_MS)
    return int(jump.sum()), int(turn.sum())


def _turn_label(heading: np.ndarray, position: np.ndarray) -> str:
    """Straight / left / right / u-turn / stationary over a stretch of a track (the thresholds of the
    generator's behaviour label: 35° for a turn, 150° for a U-turn, 1 m for stationary)."""
    if np.linalg.norm(np.diff(position, axis=0), axis=1).sum() < 1.0:
        return "stationary"
    dh = float(np.unwrap(heading)[-1] - np.unwrap(heading)[0])
    if abs(dh) > np.radians(150):
        return "u_turn"
    if dh > np.radians(35):
        return "left_turn"
    if dh < -np.radians(35):
        return "right_turn"
    return "straight"


@dataclass
class Tally:
    """Everything the datasheet shows, accumulated scenario by scenario."""

    scenes: int = 0
    independence: list[SplitIndependence] = field(default_factory=list)  # per split, from the manifest
    tracks: list[int] = field(default_factory=list)
    lanes: list[int] = field(default_factory=list)
    crosswalks: list[int] = field(default_factory=list)
    types: Counter = field(default_factory=Counter)
    categories: Counter = field(default_factory=Counter)
    static_scenes: int = 0
    speed: dict[str, list[np.ndarray]] = field(default_factory=dict)
    accel: dict[str, list[np.ndarray]] = field(default_factory=dict)
    yaw: dict[str, list[np.ndarray]] = field(default_factory=dict)
    behaviour: Counter = field(default_factory=Counter)
    # manifest labels over the first 3/6/9/12 s (turns and SUMO's lane changes)
    behaviour_by_horizon: dict[int, Counter] = field(
        default_factory=lambda: {h: Counter() for h in HORIZONS_S}
    )
    turns: dict[int, Counter] = field(default_factory=lambda: {h: Counter() for h in HORIZONS_S})
    cv_fde: dict[int, list[float]] = field(default_factory=lambda: {h: [] for h in HORIZONS_S})
    track_steps: int = 0
    bad_position: int = 0
    bad_heading: int = 0
    bad_tracks: int = 0
    bad_focal: int = 0
    worst: list[tuple[float, str, str, int]] = field(default_factory=list)
    # per network (the scenario's city_name): (tracks, lane segments) of each scene
    networks: dict[str, list[tuple[int, int]]] = field(default_factory=dict)

    def add(
        self,
        sc: Scenario,
        lanes: int,
        crosswalks: int,
        label: str | None,
        by_horizon: dict[int, str] | None = None,
    ) -> None:
        self.scenes += 1
        self.tracks.append(len(sc.tracks))
        self.lanes.append(lanes)
        self.networks.setdefault(sc.city_name, []).append((len(sc.tracks), lanes))
        self.crosswalks.append(crosswalks)
        static = False
        for tr in sc.tracks:
            kind = tr.object_type.value
            self.types[kind] += 1
            self.categories[TrackCategory(tr.category).name] += 1
            static |= kind in ("static", "background", "construction", "riderless_bicycle", "unknown")
            self.track_steps += len(tr.timesteps)
            spd = np.linalg.norm(tr.velocity, axis=1)
            self.speed.setdefault(kind, []).append(spd)
            nxt = np.flatnonzero(np.diff(tr.timesteps) == 1)
            self.accel.setdefault(kind, []).append((spd[nxt + 1] - spd[nxt]) * STEP_HZ)
            moving = np.maximum(spd[nxt], spd[nxt + 1]) > MOVING_MS
            dh = (tr.heading[nxt + 1] - tr.heading[nxt] + np.pi) % (2 * np.pi) - np.pi
            self.yaw.setdefault(kind, []).append(dh[moving] * STEP_HZ)
            bp, bh = impossible_steps(tr)
            self.bad_position += bp
            self.bad_heading += bh
            if bp or bh:
                self.bad_tracks += 1
                self.bad_focal += tr.track_id == sc.focal_track_id
                self.worst.append((float(bp + bh), sc.scenario_id, tr.track_id, kind))  # type: ignore[arg-type]
        self.static_scenes += static
        if label is not None:
            self.behaviour[label] += 1
        for h, lab in (by_horizon or {}).items():
            self.behaviour_by_horizon[h][lab] += 1
        focal = sc.focal_track
        h0 = sc.num_observed - 1
        at = {int(t): i for i, t in enumerate(focal.timesteps)}
        if h0 not in at:
            return
        i0 = at[h0]
        for h in HORIZONS_S:
            t = h0 + h * STEP_HZ
            if t in at:
                i = at[t]
                self.turns[h][_turn_label(focal.heading[i0 : i + 1], focal.position[i0 : i + 1])] += 1
                pred = focal.position[i0] + focal.velocity[i0] * h
                self.cv_fde[h].append(float(np.linalg.norm(pred - focal.position[i])))


def _scenario_folders(data: Path) -> list[tuple[str, Path]]:
    if not data.is_dir():
        raise PctpError(f"{data}: no such dataset folder")
    out = []
    for split in SPLITS:
        d = data / split
        if d.is_dir():
            out += [(split, p) for p in sorted(d.iterdir()) if p.is_dir() and not p.name.startswith(".")]
    if not out:
        raise PctpError(f"{data}: no scenarios (expected <split>/<scenario_id>/scenario_<id>.parquet)")
    return out


def _num_observed(data: Path) -> int:
    """History length: the recipe's (dataset.json), else AV2's."""
    info = data / DATASET_INFO_FILE
    if info.is_file():
        try:
            return int(orjson.loads(info.read_bytes())["recipe"]["window"]["history"])
        except (orjson.JSONDecodeError, KeyError, TypeError, ValueError):
            raise PctpError(f"{info}: not a pctp-sumo dataset.json (no recipe.window.history)") from None
    return AV2_HISTORY_STEPS


def _labels(data: Path) -> dict[str, tuple[str, dict[int, str]]]:
    """scenario id → (full-future behaviour label, {horizon s: label over that horizon}) from the
    manifest; the per-horizon labels are absent in datasets made before they were recorded."""
    t = read_manifest(data, ["scenario_id", "focal_behaviour", *(behaviour_column(s) for s in HORIZONS_S)])
    if t is None:
        return {}
    per_h = {s: t[behaviour_column(s)].tolist() for s in HORIZONS_S if behaviour_column(s) in t.columns}
    return {
        sid: (label, {s: v[i] for s, v in per_h.items() if isinstance(v[i], str)})
        for i, (sid, label) in enumerate(zip(t["scenario_id"].tolist(), t["focal_behaviour"].tolist()))
    }


def _independence(data: Path) -> list[SplitIndependence]:
    """Per split: runs, windows, the largest share of one run (empty without a manifest)."""
    cols = ["split", "run_id", "window_start", "history", "future"]
    m = read_manifest(data, cols)
    return split_independence(m) if m is not None and set(cols) <= set(m.columns) else []


def _map_counts(path: Path) -> tuple[int, int]:
    try:
        doc = orjson.loads(path.read_bytes())
        return len(doc["lane_segments"]), len(doc.get("pedestrian_crossings", {}))
    except OSError as e:
        raise PctpError(f"{path}: cannot read map: {e.strerror}") from None
    except (orjson.JSONDecodeError, KeyError, TypeError) as e:
        raise PctpError(f"{path}: not an AV2 map ({type(e).__name__}: {e})") from None


def collect(data: str | Path) -> Tally:
    """Read every scenario under ``data`` into a Tally (PctpError naming the first bad file)."""
    from pctp_sumo.data.reader import read_scenario

    data = Path(data)
    folders = _scenario_folders(data)
    num_observed = _num_observed(data)
    labels = _labels(data)
    tally = Tally(independence=_independence(data))
    for _, folder in folders:
        sid = folder.name
        parquet, amap = folder / f"scenario_{sid}.parquet", folder / f"log_map_archive_{sid}.json"
        if not parquet.is_file():
            raise PctpError(f"{folder}: no scenario_{sid}.parquet in the scenario folder")
        sc = read_scenario(parquet, num_observed=num_observed)
        if not any(t.track_id == sc.focal_track_id for t in sc.tracks):
            raise PctpError(f"{parquet}: focal track {sc.focal_track_id!r} is not among the tracks")
        lanes, crosswalks = _map_counts(amap)
        label, by_horizon = labels.get(sid, (None, {}))
        tally.add(sc, lanes, crosswalks, label, by_horizon)
    return tally


def _cat(arrays: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(arrays) if arrays else np.zeros(0)


def _q(x: np.ndarray | list, fmt: str = "{:.1f}") -> str:
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return "–"
    p = np.percentile(x, [5, 50, 95])
    return f"{fmt.format(x.mean())} (median {fmt.format(p[1])}, 5–95%: {fmt.format(p[0])}–{fmt.format(p[2])})"


def summary_rows(t: Tally) -> list[tuple[str, str, str]]:
    """(measure, ours, AV2 reference) rows for the terminal and the datasheet's first table."""
    per_scene = ", ".join(f"{n / max(t.scenes, 1):.1f} {k}" for k, n in t.types.most_common())
    rows = [
        ("scenarios", str(t.scenes), "250,000 in the release"),
        ("tracks per scene", _q(t.tracks), AV2_REFERENCE["tracks per scene"]),
        ("lane segments per scene", _q(t.lanes), AV2_REFERENCE["lane segments per scene"]),
        ("crosswalks per scene", _q(t.crosswalks), AV2_REFERENCE["crosswalks per scene"]),
        ("object types (per scene)", per_scene or "–", AV2_REFERENCE["object types"]),
        ("scenes with static/parked objects", f"{t.static_scenes} of {t.scenes}", "–"),
        (
            "impossible steps",
            f"{t.bad_position + t.bad_heading} of {t.track_steps} track-steps "
            f"({t.bad_position} position, {t.bad_heading} heading; {t.bad_tracks} tracks, "
            f"{t.bad_focal} focal)",
            AV2_REFERENCE["impossible steps"],
        ),  # fmt: skip
    ]
    for h in HORIZONS_S:
        rows.append((f"constant-velocity FDE at {h} s (focal)",
                     _q(t.cv_fde[h], "{:.2f}") + f" m, n={len(t.cv_fde[h])}", "–"))  # fmt: skip
    return rows


# The motion panels: (what, axis label, the range drawn). Values beyond the range are counted on
# the panel, not piled into its edge bins.
MOTION_PANELS: Final = (
    ("speed", "speed (m/s)", (0.0, 35.0)),
    ("accel", "acceleration (m/s²)", (-8.0, 8.0)),
    ("yaw", "yaw rate while moving (rad/s)", (-2.0, 2.0)),
)


def type_colours(kinds: list[str]) -> dict[str, str]:
    """One colour per object type, the same in every panel: a type with no samples in a panel leaves
    its colour unused there instead of handing it to the next type."""
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt

    cycle = plt.get_cmap("tab10").colors
    return {k: mcolors.to_hex(cycle[i % len(cycle)]) for i, k in enumerate(kinds)}


def motion_figure(t: Tally, kinds: list[str]):  # -> matplotlib Figure
    """Speed, acceleration and yaw rate per object type (density, log scale), one colour per type in
    every panel, and the share of each panel's samples beyond its range written on it."""
    import matplotlib.pyplot as plt

    colours = type_colours(kinds)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    for ax, (what, name, rng) in zip(axes, MOTION_PANELS):
        data, outside, total = getattr(t, what), 0, 0
        for kind in kinds:
            x = _cat(data.get(kind, []))
            if len(x):
                ax.hist(x, bins=60, range=rng, histtype="step", density=True, label=kind, color=colours[kind])
                outside += int(((x < rng[0]) | (x > rng[1])).sum())
                total += len(x)
        ax.set_xlabel(name)
        ax.set_yscale("log")
        share = 100.0 * outside / max(total, 1)
        ax.text(0.98, 0.95, f"beyond the axis: {outside:,} ({share:.2f} %)", transform=ax.transAxes,
                ha="right", va="top", fontsize=7)  # fmt: skip
    axes[0].legend(fontsize=7)
    return fig


def _plots(t: Tally, out: Path) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []

    def save(fig: object, name: str, title: str) -> None:
        fig.tight_layout()  # type: ignore[attr-defined]
        fig.savefig(out / name, dpi=90)  # type: ignore[attr-defined]
        plt.close(fig)  # type: ignore[arg-type]
        figs.append((name, title))

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    for ax, vals, name, ref in (
        (axes[0], t.tracks, "tracks per scene", 58),
        (axes[1], t.lanes, "lane segments per scene", 71),
        (axes[2], t.crosswalks, "crosswalks per scene", 6),
    ):
        ax.hist(vals, bins=30, color="tab:blue")
        ax.axvline(ref, color="tab:red", ls="--", label=f"AV2 sample: {ref}")
        ax.set_xlabel(name)
        ax.legend(fontsize=8)
    save(fig, "scene_counts.png", "Tracks, lane segments and crosswalks per scene (AV2 sample dashed)")

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    kinds = [k for k, _ in t.types.most_common()]
    axes[0].bar(kinds, [t.types[k] / max(t.scenes, 1) for k in kinds], color="tab:blue")
    axes[0].set_ylabel("tracks per scene")
    axes[0].tick_params(axis="x", rotation=30)
    cats = [c.name for c in TrackCategory]
    axes[1].bar(cats, [t.categories[c] / max(t.scenes, 1) for c in cats], color="tab:green")
    axes[1].set_ylabel("tracks per scene")
    axes[1].tick_params(axis="x", rotation=20)
    save(fig, "type_category_mix.png", "Object-type and category mix (tracks per scene)")

    fig = motion_figure(t, kinds)
    save(fig, "motion_per_type.png", "Speed, acceleration and yaw rate per object type (per state, density)")

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    labels = sorted({k for c in t.turns.values() for k in c})
    width = 0.8 / len(HORIZONS_S)
    for j, h in enumerate(HORIZONS_S):
        n = max(sum(t.turns[h].values()), 1)
        axes[0].bar(np.arange(len(labels)) + j * width, [t.turns[h][k] / n for k in labels], width,
                    label=f"{h} s (n={sum(t.turns[h].values())})")  # fmt: skip
    axes[0].set_xticks(np.arange(len(labels)) + 0.4 - width / 2, labels, rotation=20)
    axes[0].set_ylabel("share of focal agents")
    axes[0].legend(fontsize=7)
    beh = [k for k, _ in t.behaviour.most_common()]
    axes[1].bar(beh, [t.behaviour[k] / max(sum(t.behaviour.values()), 1) for k in beh], color="tab:purple")
    axes[1].tick_params(axis="x", rotation=30)
    axes[1].set_ylabel("share (full future, manifest label)")
    save(fig, "focal_behaviour.png", "Focal behaviour: turns by horizon (left), full-future label (right)")

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for h in HORIZONS_S:
        if t.cv_fde[h]:
            ax.hist(np.clip(t.cv_fde[h], 0, 80), bins=40, range=(0, 80), histtype="step",
                    label=f"{h} s (n={len(t.cv_fde[h])})")  # fmt: skip
    ax.set_xlabel("constant-velocity FDE of the focal agent (m)")
    ax.legend(fontsize=8)
    save(fig, "cv_fde.png", "Constant-velocity FDE at 3/6/9/12 s (a difficulty measure)")
    return figs


def _provenance(data: Path) -> str:
    info = data / DATASET_INFO_FILE
    if not info.is_file():
        return ""
    d = orjson.loads(info.read_bytes())
    return (f"Dataset: recipe `{d.get('name')}` (digest `{d.get('recipe_digest')}`, seed "
            f"{d.get('recipe', {}).get('seed')}), SUMO {d.get('sumo_version')}, pctp-sumo "
            f"{d.get('pctp_sumo_version')}.")  # fmt: skip


def datasheet_markdown(t: Tally, data: Path, figs: list[tuple[str, str]]) -> str:
    lines = [
        f"# Datasheet: `{data.name}`",
        "",
        f"Made by `pctp-sumo stats {data}`. AV2 figures are those of the real sample scenario in "
        "av2-api's test data (one scene) and of the AV2 release, cited as figures only.",
        "",
        _provenance(data),
        "",
        "| measure | this dataset | AV2 |",
        "|---|---|---|",
        *[f"| {a} | {b} | {c} |" for a, b, c in summary_rows(t)],
        "",
        *(
            [
                "## Independence by split",
                "",
                "The simulation run is the unit of independence: its scenes share its traffic.",
                "",
                *independence_lines(t.independence),
                "",
            ]
            if t.independence
            else []
        ),
        "Impossible step: between consecutive 0.1 s steps of one track, the box moves more than 1 m "
        "beyond 0.1 s × its reported speed, or its heading turns more than 0.4 rad while it moves "
        "faster than 1 m/s.",
        "",
        "## Per object type",
        "",
        "| type | tracks | per scene | speed m/s (mean, 95%) | abs. accel. m/s² (95%) "
        "| abs. yaw rate rad/s (95%, moving) |",
        "|---|---|---|---|---|---|",
    ]
    for kind, n in t.types.most_common():
        s, a, y = _cat(t.speed.get(kind, [])), _cat(t.accel.get(kind, [])), _cat(t.yaw.get(kind, []))
        p = lambda x, q=95: f"{np.percentile(np.abs(x), q):.2f}" if len(x) else "–"  # noqa: E731
        lines.append(f"| {kind} | {n} | {n / max(t.scenes, 1):.1f} | "
                     f"{s.mean() if len(s) else 0:.1f}, {p(s)} | {p(a)} | {p(y)} |")  # fmt: skip
    head = "| network | scenes | tracks per scene | lane segments per scene | source |"
    lines += ["", "## Networks", "", head, "|---|---|---|---|---|"]
    for name, rows in sorted(t.networks.items()):
        tr, ln = np.mean([r[0] for r in rows]), np.mean([r[1] for r in rows])
        lines.append(
            f"| {name} | {len(rows)} | {tr:.1f} | {ln:.1f} | {network_source(name) or 'a user network'} |"
        )
    lines += ["", "## Track categories", "", "| category | tracks | per scene |", "|---|---|---|"]
    for c in TrackCategory:
        lines.append(f"| {c.name} | {t.categories[c.name]} | {t.categories[c.name] / max(t.scenes, 1):.1f} |")
    lines += ["", "## Focal behaviour", "", "| horizon | " + " | ".join(sorted({k for c in t.turns.values()
              for k in c})) + " |"]  # fmt: skip
    labels = sorted({k for c in t.turns.values() for k in c})
    lines.append("|---|" + "---|" * len(labels))
    for h in HORIZONS_S:
        n = max(sum(t.turns[h].values()), 1)
        lines.append(f"| {h} s (n={sum(t.turns[h].values())}) | "
                     + " | ".join(f"{100 * t.turns[h][k] / n:.0f}%" for k in labels) + " |")  # fmt: skip
    per_h = {h: c for h, c in t.behaviour_by_horizon.items() if c}
    if per_h:
        kinds = sorted({k for c in per_h.values() for k in c})
        lines += [
            "",
            "Manifest labels over each horizon (turns from the heading change; lane changes from SUMO's "
            "lane-change output, which the Parquet tracks do not carry):",
            "",
            "| horizon | " + " | ".join(kinds) + " |",
            "|---|" + "---|" * len(kinds),
        ]
        for h, c in per_h.items():
            n = max(sum(c.values()), 1)
            lines.append(
                f"| {h} s (n={sum(c.values())}) | "
                + " | ".join(f"{100 * c[k] / n:.0f}%" for k in kinds)
                + " |"
            )
    if t.behaviour:
        total = sum(t.behaviour.values())
        mix = ", ".join(f"{k} {100 * v / total:.0f}%" for k, v in t.behaviour.most_common())
        lines += [
            "",
            f"Full-future label from the manifest (lane changes from SUMO's lane-change output): {mix}.",
        ]
    lines += [""]
    for name, title in figs:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    return "\n".join(lines)


#: What ``stats`` wrote into a datasheet folder before it kept a list of its files.
_LEGACY_FILES = frozenset({"datasheet.md", "scene_counts.png", "type_category_mix.png",
                           "motion_per_type.png", "focal_behaviour.png", "cv_fde.png"})  # fmt: skip


def run_stats(data: str | Path, out: str | Path | None = None, progress: bool = True) -> Tally:
    """Collect, print the short table, and write ``datasheet.md`` + PNGs into ``out`` atomically
    (default ``<data>/datasheet``). ``out`` must be new, empty, or a datasheet folder that ``stats``
    wrote: any other folder (the dataset itself, a user's folder) is refused, never emptied."""
    data = Path(data)
    out = Path(out) if out is not None else data / "datasheet"
    if not str(out).strip():
        raise PctpError("--out is empty; give a folder for the datasheet")
    check_owned_dir(out, "datasheet folder", legacy=_LEGACY_FILES)
    tally = collect(data)
    tmp: Path | None = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
        figs = _plots(tally, tmp)
        (tmp / "datasheet.md").write_text(datasheet_markdown(tally, data, figs))
        check_owned_dir(out, "datasheet folder", legacy=_LEGACY_FILES)  # nothing new appeared
        replace_owned_dir(out, tmp)
    except OSError as e:
        raise PctpError(f"{out}: cannot write the datasheet: {e.strerror or e}") from None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)  # the folder this call made, if still there
    if progress:
        width = max(len(a) for a, _, _ in summary_rows(tally))
        for a, b, _ in summary_rows(tally):
            print(f"{a:<{width}}  {b}")
        for line in independence_lines(tally.independence) if tally.independence else []:
            print(line)
        print(f"datasheet -> {out / 'datasheet.md'}", file=sys.stderr)
    return tally
