"""The report's paired sections: PCTP against each baseline, and each schedule or ablation against
the full model, as per-agent paired differences with a 95 % bootstrap interval clustered by
simulation run (crossed with seeds) and a seed-level t-interval, the minimum detectable effect, and
the reading taken with the wider interval (``pctp_sumo.metrics.paired``), for focal agents and for
all scored agents, by focal behaviour at the longest horizon; plus the learning curves and how much
each cell still moved at the end. One sign convention throughout: A − B in % of B, negative = A has
the lower error.

Inputs are the cells' ``rows.parquet`` (one row per scored agent, written by the sweep) and the
``val_curve`` of their ``metrics.json``. Files written: ``paired.csv``, ``gap_change.csv`` (how
PCTP's gap to each baseline moves from the shortest horizon to each longer one, paired across
horizons on the same agents), ``convergence.csv``, ``paired_gain_vs_horizon.png``,
``learning_curves.png``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import CELL_ROWS_FILE, HEADLINE_METRICS, SELECTION_METRIC, STEP_HZ
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_path
from pctp_sumo.metrics.intervals import MIN_RUNS, MIN_SEEDS, POWER
from pctp_sumo.metrics.paired import (
    BOOT_REPLICATES,
    GapChange,
    PairedDifference,
    bootstrap_gap_change,
    paired_differences,
)
from pctp_sumo.sweep import plots
from pctp_sumo.sweep.result import CellResult
from pctp_sumo.sweep.spec import PlanItem

# The headline metrics with the selection metric first: brier-minFDE, minFDE, minADE, MR.
PAIRED_METRICS = tuple(HEADLINE_METRICS[i] for i in (2, 1, 0, 3))
assert PAIRED_METRICS[0] == SELECTION_METRIC
CURVE_METRIC = "val_brier_minFDE_6"
# focal behaviour labels of the manifest, grouped as the study reads them
BEHAVIOUR_GROUPS = {
    "straight": "straight",
    "stop_and_go": "stop and go",
    "left_turn": "turn",
    "right_turn": "turn",
    "u_turn": "turn",
    "lane_change_left": "lane change",
    "lane_change_right": "lane change",
}
LATE_SHARE = 0.2  # "settled": the val metric moves < 2 % over the last 20 % of the steps


def cached_rows(items: Sequence[PlanItem], runs: Path) -> dict[str, pd.DataFrame]:
    """Cell key → its ``rows.parquet`` in the sweep's cell folders (cells without one, unfinished or
    made before it existed, are left out; a damaged one is a PctpError naming it)."""
    out = {}
    for it in items:
        path = runs / it.cell.key / CELL_ROWS_FILE
        if it.cell.key not in out and path.is_file():
            out[it.cell.key] = _read_rows(path)
    return out


def focal_rows(rows: pd.DataFrame, metrics: Sequence[str]) -> pd.DataFrame:
    """A cell's focal rows: the pair keys, each scene's simulation run and window (the paired
    intervals' clusters, as the sweep wrote them) and ``metrics``."""
    focal = rows[rows["is_focal"]].reset_index(drop=True)
    return focal[["scenario_id", "track_id", "run_id", "window_start", *metrics]]


def load_rows(
    items: Sequence[PlanItem], runs: Path | Mapping[str, pd.DataFrame]
) -> dict[tuple[str, str, float], pd.DataFrame]:
    """(family, label, horizon_s) → every seed's rows (a ``seed`` column added), from the cell
    folders under ``runs`` or from a mapping cell key → rows (a report's archive)."""
    by_key = cached_rows(items, runs) if isinstance(runs, Path) else runs
    frames: dict[tuple[str, str, float], list[pd.DataFrame]] = {}
    for it in items:
        if it.cell.key in by_key:
            df = by_key[it.cell.key].assign(seed=it.cell.seed)
            frames.setdefault((it.family, it.label, it.cell.horizon / STEP_HZ), []).append(df)
    return {k: pd.concat(v, ignore_index=True) for k, v in frames.items()}


_ROW_KEYS = ("scenario_id", "track_id", "is_focal")


def _read_rows(path: Path) -> pd.DataFrame:
    redo = "delete it and the cell's metrics.json to redo that cell"
    try:
        df = pd.read_parquet(path)
    except Exception as e:  # noqa: BLE001 - pyarrow raises several kinds for a damaged file
        raise PctpError(f"{path}: unreadable ({type(e).__name__}); {redo}") from None
    missing = [c for c in _ROW_KEYS if c not in df.columns]
    if missing:
        raise PctpError(f"{path}: not a cell's rows (no column {missing[0]!r}); {redo}")
    return df


def _subsets(df: pd.DataFrame) -> dict[str, pd.DataFrame]:
    return {"focal": df[df["is_focal"]], "all scored": df}


SIGN = (
    "Sign convention, everywhere in this report: A − B in % of B's mean on the same agents and seeds; "
    "negative means A (PCTP, or the row's variant) has the lower error."
)


def _reading_fields(d: PairedDifference | GapChange) -> dict[str, Any]:
    """The result's fields plus the reading: which interval, its bounds, and whether it is called."""
    extra: dict[str, Any] = {"reading": str(d.reading), "read_low": d.read_low, "read_high": d.read_high}
    if isinstance(d, PairedDifference):
        extra |= {"pct_read_low": d.pct_read_low, "pct_read_high": d.pct_read_high}
    return asdict(d) | {"unit": str(d.unit)} | extra | {"significant": d.significant}


def _record(comparison: str, subset: str, h: float, a: str, b: str, res: dict[str, PairedDifference]):
    return [
        {"comparison": comparison, "subset": subset, "horizon_s": h, "a": a, "b": b, "metric": m}
        | _reading_fields(d)
        for m, d in res.items()
    ]


def paired_table(rows: dict[tuple[str, str, float], pd.DataFrame], reference: str) -> pd.DataFrame:
    """Every comparison of the report as one long table (a row per comparison × subset × metric).
    ``reference`` is the schedules family's label of the default schedule (the full model)."""
    recs: list[dict[str, Any]] = []
    methods = {(lb, h): df for (fam, lb, h), df in rows.items() if fam == "methods"}
    horizons = sorted({h for _, h in methods})
    for h in horizons:
        ours = methods.get(("pctp", h))
        if ours is None:
            continue
        for (base, hb), theirs in methods.items():
            if hb != h or base == "pctp":
                continue
            for subset, a in _subsets(ours).items():
                b = _subsets(theirs)[subset]
                recs += _record(
                    "pctp vs baseline", subset, h, "pctp", base, paired_differences(a, b, PAIRED_METRICS)
                )
    if horizons and ("pctp", horizons[-1]) in methods:
        h = horizons[-1]
        ours, focal_of = methods[("pctp", h)], {}
        for base in [lb for lb, hb in methods if hb == h and lb != "pctp"]:
            focal_of[base] = methods[(base, h)]
        for group in dict.fromkeys(BEHAVIOUR_GROUPS.values()):
            labels = [k for k, v in BEHAVIOUR_GROUPS.items() if v == group]
            a = ours[ours["is_focal"] & ours["focal_behaviour"].isin(labels)]
            for base, theirs in focal_of.items():
                b = theirs[theirs["is_focal"]]
                res = paired_differences(a, b, PAIRED_METRICS)
                recs += _record("by behaviour", group, h, "pctp", base, res)
    for family, ref in (("schedules", reference), ("ablations", "full")):
        fam = {(lb, h): df for (f, lb, h), df in rows.items() if f == family}
        for (label, h), a in fam.items():
            rivals = {ref: fam.get((ref, h)), "qcnet": methods.get(("qcnet", h))}
            for base, b in rivals.items():
                if b is None or base == label:
                    continue
                res = paired_differences(a[a["is_focal"]], b[b["is_focal"]], PAIRED_METRICS)
                recs += _record(family, "focal", h, label, base, res)
    return pd.DataFrame.from_records(recs)


def gap_change_table(rows: dict[tuple[str, str, float], pd.DataFrame]) -> pd.DataFrame:
    """PCTP − baseline (% of the baseline) at the shortest horizon against each longer one, on the
    focal agents and seeds both horizons share (``bootstrap_gap_change``): does the gap grow with the
    horizon? A row per baseline × longer horizon × metric."""
    methods = {(lb, h): df[df["is_focal"]] for (fam, lb, h), df in rows.items() if fam == "methods"}
    horizons = sorted(h for lb, h in methods if lb == "pctp")
    recs: list[dict[str, Any]] = []
    for base in dict.fromkeys(lb for lb, _ in methods if lb != "pctp"):
        near = next((h for h in horizons if (base, h) in methods), None)
        for far in (h for h in horizons if near is not None and h > near and (base, h) in methods):
            frames = [methods[k] for k in (("pctp", near), (base, near), ("pctp", far), (base, far))]
            for m in PAIRED_METRICS:
                g = bootstrap_gap_change(*frames, m)
                recs.append({"b": base, "near_s": near, "far_s": far, "metric": m} | _reading_fields(g))
    return pd.DataFrame.from_records(recs)


def _gap_change_section(gaps: pd.DataFrame) -> list[str]:
    if gaps.empty:
        return []
    lines = [
        "## Does PCTP's gap change with the horizon? (paired across horizons)",
        "",
        "PCTP − B in % of B at the shortest horizon and at a longer one, on the same focal agents and "
        "seeds, and the change between them in percentage points (negative: PCTP gains on B as the "
        "horizon grows), with its run-clustered bootstrap interval (each replicate draws the same runs "
        "and seeds for both horizons), the t-interval of the per-seed changes, and the MDE. "
        "**Bold**: significant (see the rule above).",
        "",
        "| from → to | B | n: agents × runs × seeds |"
        + "".join(f" {m}: near % → far %, change · runs · seeds · MDE |" for m in PAIRED_METRICS),
        "|---" * (3 + len(PAIRED_METRICS)) + "|",
    ]
    for (base, near, far), g in gaps.groupby(["b", "near_s", "far_s"], sort=False):
        g = g.set_index("metric")
        cells = []
        for m in PAIRED_METRICS:
            d = g.loc[m]
            if not np.isfinite(d["change"]):
                cells.append("–")
                continue
            mark = "**" if d["significant"] else ""
            cells.append(
                f"{d['near_pct']:+.1f} → {d['far_pct']:+.1f}, {mark}{d['change']:+.1f}{mark}"
                + _intervals(d["ci_low"], d["ci_high"], d["seed_low"], d["seed_high"], d["mde"], d["reading"])
            )
        first = g.iloc[0]
        lines.append(f"| {near:g} s → {far:g} s | {base} | {_n(first)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def convergence_table(items: Sequence[PlanItem], results: dict[str, CellResult]) -> pd.DataFrame:
    """Per finished cell: its steps, the val metric at the end and about ``LATE_SHARE`` of the steps
    before, and the change between them in % (negative: still improving)."""
    recs, seen = [], set()
    for it in items:
        res = results.get(it.cell.key)
        if res is None or it.cell.key in seen or not res.val_curve:
            continue
        seen.add(it.cell.key)
        curve = [(p["step"], p.get(CURVE_METRIC)) for p in res.val_curve if p.get(CURVE_METRIC) is not None]
        if not curve or curve[-1][0] == 0:  # an untrained method (constant velocity)
            continue
        steps = np.array([s for s, _ in curve], float)
        vals = np.array([v for _, v in curve], float)
        late = int(np.argmin(np.abs(steps - (1 - LATE_SHARE) * steps[-1])))
        change = 100.0 * (vals[-1] - vals[late]) / vals[late] if late < len(vals) - 1 else np.nan
        recs.append(
            {
                "family": it.family,
                "label": it.label,
                "horizon_s": it.cell.horizon / STEP_HZ,
                "seed": it.cell.seed,
                "key": it.cell.key,
                "steps": int(steps[-1]),
                "val_late": vals[late],
                "val_final": vals[-1],
                "val_best": float(vals.min()),
                "late_change_pct": change,
            }
        )
    return pd.DataFrame.from_records(recs)


def _bounds(lo: float, hi: float) -> str:
    return f"[{lo:+.1f}, {hi:+.1f}]" if np.isfinite(lo) and np.isfinite(hi) else "[–]"


def _intervals(lo: float, hi: float, slo: float, shi: float, mde: float, reading: str) -> str:
    """`` · runs [..] · seeds [..] · MDE x``, the interval the reading uses marked ◂."""
    run, seed = (" ◂" if reading == "bootstrap" else ""), (" ◂" if reading == "seed" else "")
    mde_s = f"{mde:.1f}" if np.isfinite(mde) else "–"
    return f" · runs {_bounds(lo, hi)}{run} · seeds {_bounds(slo, shi)}{seed} · MDE {mde_s}"


def _n(first: pd.Series) -> str:
    unit = "runs" if first.get("unit", "run") == "run" else "scenes (no run ids)"
    return f"{int(first['rows'])} × {int(first['clusters'])} {unit} × {int(first['seeds'])}"


def _cell(d: pd.Series) -> str:
    """A / B means, A − B in % of B (bold where significant), both intervals and the MDE."""
    mark = "**" if d["significant"] else ""
    if not np.isfinite(d["pct"]):
        return f"{d['mean_a']:.3f} / {d['mean_b']:.3f}, {d['diff']:+.3f} (B's mean is 0: no %)"
    return f"{d['mean_a']:.3f} / {d['mean_b']:.3f}, {mark}{d['pct']:+.1f}{mark}" + _intervals(
        d["pct_low"], d["pct_high"], d["pct_seed_low"], d["pct_seed_high"], d["pct_mde"], d["reading"]
    )


def _diff_table(df: pd.DataFrame, by: str, by_title: str) -> list[str]:
    """Markdown: a row per ``by`` value and baseline, a column per metric: A mean, B mean, the
    difference A − B in % of B, its run-clustered and seed-level intervals and the MDE."""
    head = f"| {by_title} | B | n: agents × runs × seeds |" + "".join(
        f" {m}: A / B, A − B % · runs · seeds · MDE |" for m in PAIRED_METRICS
    )
    lines = [head, "|---" * (3 + len(PAIRED_METRICS)) + "|"]
    for (key, base), g in df.groupby([by, "b"], sort=False):
        g = g.set_index("metric")
        first = g.iloc[0]
        if not first["rows"]:
            continue
        cells = []
        for m in PAIRED_METRICS:
            if m not in g.index or not np.isfinite(g.loc[m, "diff"]):
                cells.append("–")
                continue
            cells.append(_cell(g.loc[m]))
        shown = f"{key:g} s" if isinstance(key, float) else str(key)
        lines.append(f"| {shown} | {base} | {_n(first)} | " + " | ".join(cells) + " |")
    return lines


def method_lines() -> list[str]:
    """How the paired intervals are made and read (said once, before the first table)."""
    return [
        SIGN,
        "",
        "Each comparison pairs the two cells on the same agents and training seeds; all-scored rows "
        "are first reduced to one per (simulation run, window, track), since the focal siblings of "
        "one window share every input. Two 95 % intervals of A − B (in % of B) are shown: **runs**, "
        f"a bootstrap ({BOOT_REPLICATES:,} replicates) that draws simulation runs (every scene of a "
        "drawn run: the run is the unit of independence) and seeds with replacement, crossed, the "
        "same draws for A and B; **seeds**, the t-interval over the per-seed gaps, mean ± "
        "t(n − 1, 0.975) · sd / √n. The reading uses the wider of the two (marked ◂). MDE: the "
        f"minimum detectable effect at {POWER:.0%} power from the per-seed spread, "
        "(t(n − 1, 0.975) + t(n − 1, 0.80)) · sd / √n, in % of B: a gap smaller than it is too small "
        "to see with this many seeds. A difference is called **significant** (bold) only when the "
        f"interval the reading uses excludes 0 and at least {MIN_RUNS} simulation runs and "
        f"{MIN_SEEDS} seeds stand behind it.",
        "",
    ]


def paired_sections(
    items: Sequence[PlanItem],
    results: dict[str, CellResult],
    cell_rows: Mapping[str, pd.DataFrame],
    out: Path,
    reference: str,
) -> tuple[list[str], pd.DataFrame, pd.DataFrame]:
    """The markdown of the paired sections, the paired table and the gap-change table (both empty
    without any rows); ``cell_rows``: cell key → its per-agent rows."""
    rows = load_rows(items, cell_rows)
    if not rows:
        return [], pd.DataFrame(), pd.DataFrame()
    table = paired_table(rows, reference)
    if table.empty:
        return [], table, pd.DataFrame()
    gaps = gap_change_table(rows)
    for name, frame in (("paired.csv", table), ("gap_change.csv", gaps)):
        if not frame.empty:
            with atomic_path(out / name) as tmp:
                frame.to_csv(tmp, index=False, float_format="%.5f")
    main = table[table["comparison"] == "pctp vs baseline"]
    lines = ["## PCTP against each baseline: paired differences", "", *method_lines()]
    if not main.empty:
        plots.paired_gain_vs_horizon(main, out / "paired_gain_vs_horizon.png", PAIRED_METRICS)
        lines += ["![paired gain vs horizon](paired_gain_vs_horizon.png)", ""]
        for subset in ("focal", "all scored"):
            sub = main[main["subset"] == subset]
            if not sub.empty:
                lines += [f"**{subset} agents**", "", *_diff_table(sub, "horizon_s", "horizon"), ""]
    lines += _gap_change_section(gaps)
    beh = table[table["comparison"] == "by behaviour"]
    if not beh.empty:
        h = beh["horizon_s"].iloc[0]
        lines += [
            f"## By focal behaviour at {h:g} s (paired, focal agents)",
            "",
            "Behaviour over the recorded future (manifest `focal_behaviour`): turns are left, right "
            "and U-turns; lane changes left and right.",
            "",
            *_diff_table(beh, "subset", "behaviour"),
            "",
        ]
    for family, title, ref in (
        ("schedules", "Pivot schedules", reference),
        ("ablations", "Ablations (paper Table 4) and reference-style PCTP", "full"),
    ):
        fam = table[table["comparison"] == family]
        if fam.empty:
            continue
        lines += [f"## {title}: paired differences", "", f"A = the row's variant; B = `{ref}` or qcnet.", ""]
        for h, g in fam.groupby("horizon_s"):
            lines += [f"**{h:g} s, focal agents**", "", *_diff_table(g, "a", "variant"), ""]
    return lines, table, gaps


def convergence_sections(items: Sequence[PlanItem], results: dict[str, CellResult], out: Path) -> list[str]:
    conv = convergence_table(items, results)
    if conv.empty:
        return []
    with atomic_path(out / "convergence.csv") as tmp:
        conv.to_csv(tmp, index=False, float_format="%.5f")
    plots.learning_curves(items, results, out / "learning_curves.png", CURVE_METRIC)
    lines = [
        "## Learning curves and convergence",
        "",
        "![learning curves](learning_curves.png)",
        "",
        f"Change of val brier-minFDE₆ over the last {LATE_SHARE:.0%} of each cell's steps (final vs the "
        "val point nearest 80 % of the steps; negative: still improving), mean and range over seeds. "
        "Under ±2 % reads as settled, not as converged: the schedule ends at 0 (cosine, or a WSD "
        "cool-down), so the last steps run at a fraction of the peak rate and the curve flattens "
        "whatever a longer run would reach. Whether more steps help is shown by a sweep at another "
        "budget (`eval/compare_sweeps.py`), or by the budget sections of a spec with `budgets`.",
        "",
        "| family | variant | horizon | steps | val final | change over last 20 % (%) |",
        "|---|---|---|---|---|---|",
    ]
    for (fam, label, h), g in conv.groupby(["family", "label", "horizon_s"], sort=False):
        ch = g["late_change_pct"]
        lines.append(
            f"| {fam} | {label} | {h:g} s | {int(g['steps'].max())} | {g['val_final'].mean():.3f} | "
            f"{ch.mean():+.1f} [{ch.min():+.1f}, {ch.max():+.1f}] |"
        )
    moving = conv[conv["late_change_pct"].abs() >= 2.0]
    lines += [
        "",
        f"{len(conv) - len(moving)} of {len(conv)} cells moved less than 2 % over their last 20 % of steps.",
        "",
    ]
    return lines


def _said(pct: float, lo: float, hi: float, reading: str, mde: float, unit: str = "%") -> str:
    """``-5.1 % [-9.0, -1.2] (seed-level interval; MDE 4.0 %)``."""
    which = "seed-level" if reading == "seed" else "run-clustered"
    mde_s = f"; MDE {mde:.1f} {unit}" if np.isfinite(mde) else "; one seed: no seed-level interval or MDE"
    return f"{pct:+.1f} {unit} {_bounds(lo, hi)} ({which} interval, the wider{mde_s})"


def _verdict(significant: bool, lo: float, hi: float, lower: str, higher: str) -> str:
    if significant:
        return lower if hi < 0 else higher
    if lo > 0 or hi < 0:
        return (
            f"the interval excludes 0, but fewer than {MIN_RUNS} runs or {MIN_SEEDS} seeds stand "
            "behind it: not called"
        )
    return "the interval includes 0: no difference is resolved"


def reading(
    table: pd.DataFrame, gaps: pd.DataFrame | None = None, metric: str = "brier_minFDE_6"
) -> list[str]:
    """Plain statements read off the focal-agent intervals of PCTP − QCNet-style, each with the wider
    of its run-clustered and seed-level intervals: a difference is called only where it is
    significant (that interval excludes zero, with enough runs and seeds); the study's target (PCTP ahead
    by ≥ 3 % at 6 s and by more at 12 s) is checked as stated; whether the gap changes with the
    horizon is read off the paired gap-change intervals (``gap_change_table``, one sentence per
    longer horizon) where there are any. Each variant family in the table (schedules, ablations)
    gets one sentence against its reference variant and one against QCNet-style."""
    if table.empty:
        return []
    main = table[
        (table["comparison"] == "pctp vs baseline")
        & (table["subset"] == "focal")
        & (table["b"] == "qcnet")
        & (table["metric"] == metric)
    ].sort_values("horizon_s")
    out = []
    for d in main.itertuples():
        said = _said(d.pct, d.pct_read_low, d.pct_read_high, d.reading, d.pct_mde)
        verdict = _verdict(
            d.significant, d.pct_read_low, d.pct_read_high,
            "PCTP has the lower error", "the QCNet-style decoder has the lower error",
        )  # fmt: skip
        out.append(f"At {d.horizon_s:g} s, PCTP − QCNet-style {metric} on focal agents is {said}: {verdict}.")
    by_h = {d.horizon_s: d for d in main.itertuples()}
    if 6.0 in by_h and 12.0 in by_h:
        six, twelve = by_h[6.0], by_h[12.0]
        met = (
            six.significant and six.pct_read_high <= -3.0 and twelve.significant
            and twelve.pct_read_high < 0 and twelve.pct < six.pct
        )  # fmt: skip
        out.append(
            "Target (PCTP ahead by ≥ 3 % at 6 s with its interval, and by more at 12 s, both "
            "significant): " + ("met." if met else "not met.")
        )
    trend = _trend_reading(gaps, metric)
    if trend:
        out += trend
    elif 6.0 in by_h and 12.0 in by_h:  # no paired gap change: only whether the two intervals overlap
        six, twelve = by_h[6.0], by_h[12.0]
        overlap = not (twelve.pct_read_high < six.pct_read_low or six.pct_read_high < twelve.pct_read_low)
        out.append(
            "The 6 s and 12 s intervals "
            + (
                "overlap, so these runs do not show the gap changing with the horizon."
                if overlap
                else "do not overlap."
            )
        )
    for family in ("schedules", "ablations"):
        out += _family_reading(table, family, metric)
    return out


def _trend_reading(gaps: pd.DataFrame | None, metric: str) -> list[str]:
    """One sentence per longer horizon on the gap change from the shortest one, against QCNet-style."""
    if gaps is None or gaps.empty:
        return []
    g = gaps[(gaps["b"] == "qcnet") & (gaps["metric"] == metric) & np.isfinite(gaps["change"])]
    out = []
    for d in g.sort_values("far_s").to_dict("records"):
        said = _said(d["change"], d["read_low"], d["read_high"], d["reading"], d["mde"], "points")
        verdict = _verdict(
            d["significant"], d["read_low"], d["read_high"],
            "PCTP gains on the QCNet-style decoder as the horizon grows",
            "PCTP falls further behind the QCNet-style decoder as the horizon grows",
        )  # fmt: skip
        if not d["significant"]:
            widest = max(abs(d["read_low"]), abs(d["read_high"]))
            verdict += f"; a change of up to about {widest:.0f} points is not excluded"
        out.append(
            f"From {d['near_s']:g} s to {d['far_s']:g} s (paired on the same agents), PCTP's gap moves "
            f"from {d['near_pct']:+.1f} % to {d['far_pct']:+.1f} %, a change of {said}: {verdict}."
        )
    return out


def _family_reading(table: pd.DataFrame, family: str, metric: str) -> list[str]:
    """Which variants of a family are significantly lower / higher than its reference variant (the
    one its others are compared with in ``paired_table``) and than QCNet-style (focal agents,
    ``metric``, the wider interval); the rest are listed as not resolved."""
    fam = table[(table["comparison"] == family) & (table["subset"] == "focal") & (table["metric"] == metric)]
    refs = [b for b in dict.fromkeys(fam["b"]) if b != "qcnet"]
    if not refs:
        return []
    ref, out = refs[0], []
    for b, name in ((ref, f"`{ref}`"), ("qcnet", "QCNet-style")):
        rows = fam[(fam["b"] == b) & (fam["a"] != ref)].sort_values("pct")
        if rows.empty:
            continue
        h = ", ".join(f"{x:g} s" for x in sorted(set(rows["horizon_s"])))
        groups: dict[str, list[str]] = {"lower error": [], "higher error": [], "not resolved": []}
        for d in rows.itertuples():
            key = (
                "not resolved"
                if not d.significant
                else "lower error"
                if d.pct_read_high < 0
                else "higher error"
            )
            groups[key].append(
                f"`{d.a}` {d.pct:+.1f} % {_bounds(d.pct_read_low, d.pct_read_high)} ({d.reading})"
            )
        said = "; ".join(f"{k}: {', '.join(v)}" for k, v in groups.items() if v)
        out.append(f"{family.capitalize()} at {h} against {name} ({metric}, focal agents): {said}.")
    return out
