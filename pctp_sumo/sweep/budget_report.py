"""The report's budget sections, for a spec with ``budgets``: PCTP − QCNet-style against the training
budget, per horizon, from cool-down branches of one WSD run per (method, horizon, seed).

For each horizon and budget: each method's test error (mean ± sd over seeds), the paired gap PCTP −
QCNet-style in % of QCNet-style on the focal agents with its paired bootstrap interval
(``pctp_sumo.metrics.paired``: seeds crossed with scenes, or with simulation runs where the rows carry
run ids) and its seed-level t-interval and minimum detectable effect; the same gap at equal compute
(PCTP at budget b against QCNet-style at the budget whose measured training seconds are nearest
PCTP's, on a log scale, and within a factor ``EQUAL_COMPUTE_FACTOR`` of them: half a doubling, so a
PCTP budget past QCNet-style's largest is not paired with it); and the convergence verdict: the
first budget where the gap moved by less than its interval's half-width since the budget before (the
last doubling), for each interval, or none. Files written: ``budget_gaps.csv``,
``budget_errors.csv``, ``budget_gain.png``, ``budget_curves.png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.fileio import atomic_path
from pctp_sumo.metrics.paired import paired_differences
from pctp_sumo.sweep import budget_plots
from pctp_sumo.sweep.result import CellResult
from pctp_sumo.sweep.spec import UNTRAINED_METHODS, PlanItem, SweepSpec

GAP_METRIC: Final = "brier_minFDE_6"
OURS: Final = "pctp"
RIVAL: Final = "qcnet"
TARGET_PCT: Final = -3.0  # the study's target: PCTP ahead at 12 s by at least 3 % at the largest budget
TARGET_HORIZON_S: Final = 12.0
EQUAL_STEPS, EQUAL_COMPUTE = "equal steps", "equal compute"
EQUAL_COMPUTE_FACTOR: Final = math.sqrt(2.0)  # how far apart two runs' seconds may be to count as equal
INTERVALS: Final = {"bootstrap": ("pct_low", "pct_high"), "seed-level": ("pct_seed_low", "pct_seed_high")}


@dataclass(frozen=True)
class _Key:
    label: str
    horizon_s: float
    budget: int


def _method_items(items: Sequence[PlanItem]) -> list[PlanItem]:
    return [it for it in items if it.family == "methods"]


def load_budget_rows(items: Sequence[PlanItem], rows: Mapping[str, pd.DataFrame]) -> dict[_Key, pd.DataFrame]:
    """(method, horizon, budget) → every seed's focal rows (``seed`` added), from ``rows`` (cell key →
    its rows: the report's archive); untrained methods have budget 0."""
    frames: dict[_Key, list[pd.DataFrame]] = {}
    for it in _method_items(items):
        df = rows.get(it.cell.key)
        if df is not None:
            key = _Key(it.label, it.cell.horizon / STEP_HZ, it.cell.budget)
            frames.setdefault(key, []).append(df[df["is_focal"]].assign(seed=it.cell.seed))
    return {k: pd.concat(v, ignore_index=True) for k, v in frames.items()}


def error_table(items: Sequence[PlanItem], results: dict[str, CellResult]) -> pd.DataFrame:
    """Per (method, horizon, budget): test ``GAP_METRIC`` at the full horizon (mean and sd over seeds),
    training seconds (median over seeds, so one cell slowed by other work on the machine does not move
    it; a branch counts its trunk up to the branch point) and the cool-down's own seconds."""
    recs = []
    for it in _method_items(items):
        res = results.get(it.cell.key)
        if res is None:
            continue
        value = res.metrics.metrics.get(GAP_METRIC)
        recs.append(
            {
                "method": it.label,
                "horizon_s": it.cell.horizon / STEP_HZ,
                "budget": it.cell.budget,
                "seed": it.cell.seed,
                "value": math.nan if value is None else value,
                "steps": res.steps,
                "train_seconds": res.train_seconds,
                "cooldown_seconds": res.cooldown_seconds,
            }
        )
    df = pd.DataFrame.from_records(recs)
    if df.empty:
        return df
    g = df.groupby(["method", "horizon_s", "budget"], sort=False)
    return g.agg(
        mean=("value", "mean"),
        sd=("value", "std"),
        seeds=("seed", "nunique"),
        steps=("steps", "max"),
        train_seconds=("train_seconds", "median"),
        cooldown_seconds=("cooldown_seconds", "median"),
        run_seconds=("train_seconds", "sum"),
    ).reset_index()


def equal_compute_budget(target: float, budgets: dict[int, float]) -> int | None:
    """The budget whose seconds are nearest ``target`` on a log scale, if within a factor
    ``EQUAL_COMPUTE_FACTOR`` of it; else None."""
    known = {b: s for b, s in budgets.items() if s > 0}
    if not known or target <= 0:
        return None
    best = min(known, key=lambda b: abs(math.log(known[b] / target)))
    return best if abs(math.log(known[best] / target)) <= math.log(EQUAL_COMPUTE_FACTOR) + 1e-9 else None


def gap_table(rows: dict[_Key, pd.DataFrame], errors: pd.DataFrame) -> pd.DataFrame:
    """A row per horizon × PCTP budget × reading (equal steps, equal compute): the paired gap PCTP −
    QCNet-style (% of QCNet-style, focal agents) with both intervals and the MDE."""
    recs: list[dict[str, Any]] = []
    seconds = (
        {(r.method, r.horizon_s, r.budget): r.train_seconds for r in errors.itertuples()}
        if not errors.empty
        else {}
    )
    for key in sorted((k for k in rows if k.label == OURS), key=lambda k: (k.horizon_s, k.budget)):
        h, b = key.horizon_s, key.budget
        rival_budgets = {
            k.budget: seconds.get((RIVAL, h, k.budget), 0.0)
            for k in rows
            if k.label == RIVAL and k.horizon_s == h
        }
        ours_s = seconds.get((OURS, h, b), 0.0)
        for reading, rb in ((EQUAL_STEPS, b), (EQUAL_COMPUTE, equal_compute_budget(ours_s, rival_budgets))):
            theirs = rows.get(_Key(RIVAL, h, rb)) if rb is not None else None
            if theirs is None:
                continue
            d = paired_differences(rows[key], theirs, [GAP_METRIC])[GAP_METRIC]
            recs.append(
                {
                    "horizon_s": h,
                    "budget": b,
                    "reading": reading,
                    "rival_budget": rb,
                    "seconds": ours_s,
                    "rival_seconds": rival_budgets.get(rb, math.nan),
                    "mean_a": d.mean_a,
                    "mean_b": d.mean_b,
                    "pct": d.pct,
                    "pct_low": d.pct_low,
                    "pct_high": d.pct_high,
                    "pct_seed_low": d.pct_seed_low,
                    "pct_seed_high": d.pct_seed_high,
                    "pct_mde": d.pct_mde,
                    "unit": str(d.unit),
                    "rows": d.rows,
                    "seeds": d.seeds,
                }
            )
    return pd.DataFrame.from_records(recs)


def converged_at(gaps: pd.DataFrame, interval: str) -> int | None:
    """The first budget whose equal-steps gap moved by less than its ``interval``'s half-width from the
    budget before it (``gaps``: one horizon's equal-steps rows), or None."""
    lo, hi = INTERVALS[interval]
    g = gaps.sort_values("budget").to_dict("records")
    for prev, cur in zip(g, g[1:]):
        half = (cur[hi] - cur[lo]) / 2
        if np.isfinite(half) and abs(cur["pct"] - prev["pct"]) < half:
            return int(cur["budget"])
    return None


def _fmt_ci(d: dict[str, Any], interval: str) -> str:
    lo, hi = INTERVALS[interval]
    if not (np.isfinite(d[lo]) and np.isfinite(d[hi])):
        return "–"
    mark = "**" if d[lo] > 0 or d[hi] < 0 else ""
    return f"{mark}[{d[lo]:+.1f}, {d[hi]:+.1f}]{mark}"


def _err(errors: pd.DataFrame, method: str, h: float, b: int) -> str:
    e = errors[(errors["method"] == method) & (errors["horizon_s"] == h) & (errors["budget"] == b)]
    if e.empty:
        return "–"
    r = e.iloc[0]
    return f"{r['mean']:.3f}" + (f" ± {r['sd']:.3f}" if np.isfinite(r["sd"]) else "")


def budget_reading(gaps: pd.DataFrame) -> list[str]:
    """Plain sentences: at the largest budget, per horizon, whether PCTP's lead is resolved by each
    interval; the convergence verdict; the target at 12 s."""
    if gaps.empty:
        return []
    out = []
    steps = gaps[gaps["reading"] == EQUAL_STEPS]
    for h, g in steps.groupby("horizon_s"):
        d = g.sort_values("budget").iloc[-1].to_dict()
        said = []
        for name, (lo, hi) in INTERVALS.items():
            if not (np.isfinite(d[lo]) and np.isfinite(d[hi])):
                said.append(f"no {name} interval")
            elif d[hi] < 0:
                said.append(f"PCTP ahead by the {name} interval {_fmt_ci(d, name)}")
            elif d[lo] > 0:
                said.append(f"QCNet-style ahead by the {name} interval {_fmt_ci(d, name)}")
            else:
                said.append(f"not resolved by the {name} interval {_fmt_ci(d, name)}")
        conv = {name: converged_at(g, name) for name in INTERVALS}
        verdict = "; ".join(
            f"{name}: converged at {b:,} steps" if b else f"{name}: no budget converged"
            for name, b in conv.items()
        )
        out.append(
            f"At {h:g} s and the largest budget ({int(d['budget']):,} steps), PCTP − QCNet-style "
            f"{GAP_METRIC} is {d['pct']:+.1f} % ({'; '.join(said)}; MDE {d['pct_mde']:.1f} %, "
            f"{int(d['seeds'])} seeds). Convergence ({verdict})."
        )
        if h == TARGET_HORIZON_S:
            met = d["pct"] <= TARGET_PCT and all(d[hi] < 0 for _, hi in INTERVALS.values())
            out.append(
                f"Target (PCTP ahead at {h:g} s at the largest budget by ≥ {-TARGET_PCT:g} % with both "
                f"intervals excluding 0): {'met' if met else 'not met'} ({d['pct']:+.1f} %)."
            )
    return out


def budget_sections(
    spec: SweepSpec,
    items: Sequence[PlanItem],
    results: dict[str, CellResult],
    cell_rows: Mapping[str, pd.DataFrame],
    out: Path,
) -> list[str]:
    """The markdown of the budget sections (empty without finished budget cells); ``cell_rows``: cell
    key → its rows (the report's archive)."""
    errors = error_table(items, results)
    if errors.empty or not (errors["budget"] > 0).any():
        return []
    rows = load_budget_rows(items, cell_rows)
    gaps = gap_table(rows, errors)
    for name, frame in (("budget_errors.csv", errors), ("budget_gaps.csv", gaps)):
        with atomic_path(out / name) as tmp:
            frame.to_csv(tmp, index=False, float_format="%.5f")
    fraction = float(spec.train.get("cooldown_fraction", 0.2))
    lines = [
        "## PCTP's gap against the training budget",
        "",
        f"One run per method, horizon and seed under the warmup-stable-decay schedule: warm-up, a constant "
        f"rate, and at each budget b a cool-down branch of {fraction:g}·b steps (1 − √ shape, to 0) "
        "from the constant-rate checkpoint at b, scored on the "
        f"`{spec.split}` split like a cell of its own. Gap: PCTP − QCNet-style {GAP_METRIC} on the same "
        "focal agents and seeds, % of QCNet-style; bootstrap: the paired bootstrap of "
        "`pctp_sumo.metrics.paired` (seeds crossed with its resampling unit); "
        "seed-level: mean ± t · sd / √n over the per-seed gaps; MDE: the minimum detectable "
        "effect at 80 % power from the per-seed spread. **Bold**: the interval excludes 0.",
        "",
    ]
    if not gaps.empty:
        budget_plots.gain_vs_budget(gaps[gaps["reading"] == EQUAL_STEPS], out / "budget_gain.png", INTERVALS)
        lines += ["![gap vs budget](budget_gain.png)", ""]
    floor = [m for m in dict.fromkeys(errors["method"]) if m in UNTRAINED_METHODS]
    for h in sorted(set(errors["horizon_s"])):
        g = gaps[(gaps["horizon_s"] == h) & (gaps["reading"] == EQUAL_STEPS)] if not gaps.empty else gaps
        budgets = sorted(b for b in set(errors[errors["horizon_s"] == h]["budget"]) if b > 0)
        lines += [
            f"**{h:g} s** (`{spec.split}` {GAP_METRIC} in m, mean ± sd over seeds"
            + (
                f"; floor: {', '.join(floor)} {', '.join(_err(errors, m, h, 0) for m in floor)}"
                if floor
                else ""
            )
            + ")",
            "",
            "| budget (steps) | trained steps | PCTP | QCNet-style | gap % | bootstrap 95 % CI "
            "| seed-level 95 % CI | MDE % | seeds |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for b in budgets:
            row = g[g["budget"] == b].to_dict("records") if not g.empty else []
            d = row[0] if row else None
            trained = errors[(errors["horizon_s"] == h) & (errors["budget"] == b)]["steps"].max()
            lines.append(
                f"| {b:,} | {int(trained):,} | {_err(errors, OURS, h, b)} | {_err(errors, RIVAL, h, b)} | "
                + (
                    f"{d['pct']:+.1f} | {_fmt_ci(d, 'bootstrap')} | {_fmt_ci(d, 'seed-level')} | "
                    f"{d['pct_mde']:.1f} | {int(d['seeds'])} |"
                    if d
                    else "– | – | – | – | – |"
                )
            )
        lines.append("")
    compute = gaps[gaps["reading"] == EQUAL_COMPUTE] if not gaps.empty else gaps
    if not compute.empty:
        lines += [
            "## Equal compute",
            "",
            "PCTP at budget b against QCNet-style at the budget whose measured training seconds (median "
            "over seeds, the trunk up to b included) are nearest PCTP's on a log scale, if within a "
            f"factor {EQUAL_COMPUTE_FACTOR:.2f} of them; a PCTP budget with no such QCNet-style budget "
            "has no row.",
            "",
            "| horizon | PCTP budget | PCTP s | QCNet-style budget | QCNet-style s | gap % "
            "| bootstrap 95 % CI | seed-level 95 % CI |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for d in compute.to_dict("records"):
            lines.append(
                f"| {d['horizon_s']:g} s | {int(d['budget']):,} | {d['seconds']:.0f} | "
                f"{int(d['rival_budget']):,} | {d['rival_seconds']:.0f} | {d['pct']:+.1f} | "
                f"{_fmt_ci(d, 'bootstrap')} | {_fmt_ci(d, 'seed-level')} |"
            )
        lines.append("")
    lines += ["## Convergence over the budget", ""]
    for h, g in gaps[gaps["reading"] == EQUAL_STEPS].groupby("horizon_s") if not gaps.empty else []:
        said = []
        for name in INTERVALS:
            b = converged_at(g, name)
            said.append(f"{name}: {'first at ' + format(b, ',') + ' steps' if b else 'no budget'}")
        lines.append(
            f"- {h:g} s: the gap moved by less than its interval's half-width over the last doubling "
            f"({'; '.join(said)})."
        )
    trained = [it for it in _method_items(items) if it.cell.budget]
    if trained:
        budget_plots.budget_curves(trained, results, out / "budget_curves.png")
        lines += ["", "![learning curves of the branches](budget_curves.png)", ""]
    return lines + _cost_lines(errors, spec)


def _cost_lines(errors: pd.DataFrame, spec: SweepSpec) -> list[str]:
    """Measured training seconds: each run's trunk and branches, against training every budget as a
    run of its own (the sum of the branches' lineage seconds)."""
    trained = errors[errors["budget"] > 0]
    if trained.empty:
        return []
    lines = ["## Measured cost of the budget runs", "", "| method | horizon | one WSD run (s) | "
             "each budget as its own run (s) | ratio |", "|---|---|---|---|---|"]  # fmt: skip
    for (m, h), g in trained.groupby(["method", "horizon_s"], sort=False):
        g = g.sort_values("budget")
        last = g.iloc[-1]
        # the longest branch's lineage (trunk to its point + its cool-down) plus the other cool-downs
        wsd = last["train_seconds"] + g["cooldown_seconds"].iloc[:-1].sum()
        separate = g["train_seconds"].sum()
        lines.append(f"| {m} | {h:g} s | {wsd:.0f} | {separate:.0f} | {wsd / separate:.2f} |")
    return [*lines, "", f"(median over seeds; {spec.workers} cell(s) side by side)", ""]
