"""The sweep report: ``report.md`` with tables (mean ± std over seeds), the relative gain of PCTP over
each baseline, the schedule and switch ablations, PNG plots, and the numbers as CSV.

Files in the report folder:
- ``results.csv``: one row per (family, label, horizon, seed, cut) — every number the report uses;
- ``first_second.csv``: the min-over-modes error at 1 s per method and horizon, and PCTP's over it;
- ``summary.csv``: mean/std over seeds at each cell's full horizon, per (family, label, horizon);
- ``gains.csv``: PCTP's relative gain over each baseline per horizon (paired by seed);
- ``metric_vs_horizon.png``, ``gain_vs_horizon.png``, ``schedules.png``, ``ablations.png``,
  ``metric_vs_cut.png``;
- ``report.md``.

Gain of PCTP over baseline B for an error metric m (lower is better): ``100 · (m_B − m_PCTP) / m_B``,
computed per seed on the same data, then averaged; positive means PCTP has the lower error.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import HEADLINE_METRICS, STEP_HZ, SWEEP_LOG_FILE
from pctp_sumo.evaluation.run_eval import CONVENTIONS
from pctp_sumo.fileio import atomic_path, atomic_write
from pctp_sumo.metrics import metric_columns
from pctp_sumo.sweep import archive, plots
from pctp_sumo.sweep.budget_report import budget_sections
from pctp_sumo.sweep.invocations import read_sweep_log
from pctp_sumo.sweep.paired_report import (
    PAIRED_METRICS,
    cached_rows,
    convergence_sections,
    paired_sections,
    reading,
)
from pctp_sumo.sweep.result import CellResult
from pctp_sumo.sweep.spec import PlanItem, SweepSpec, schedule_label

TABLE_METRICS = (*HEADLINE_METRICS, "minADE_1", "minFDE_1")
GAIN_METRICS = HEADLINE_METRICS
METRICS = metric_columns()


def _nan(x: float | None) -> float:
    return np.nan if x is None else x


def results_frame(items: Sequence[PlanItem], results: dict[str, CellResult]) -> pd.DataFrame:
    """Every finished (plan item, cut) as a row."""
    records = []
    for it in items:
        res = results.get(it.cell.key)
        if res is None:
            continue
        for cut, metrics in res.metrics.by_cut_steps().items():
            records.append(
                {
                    "family": it.family,
                    "label": it.label,
                    "method": it.cell.method,
                    "horizon_s": it.cell.horizon / STEP_HZ,
                    "schedule": schedule_label(it.cell.schedule) if it.cell.method == "pctp" else "",
                    "seed": it.cell.seed,
                    "cut_s": cut / STEP_HZ,
                    "rows": res.metrics.rows,
                    "train_seconds": res.train_seconds,
                    "key": it.cell.key,
                    **{m: _nan(metrics.get(m)) for m in METRICS},
                }
            )
    return pd.DataFrame.from_records(records)


def behaviour_frame(items: Sequence[PlanItem], results: dict[str, CellResult]) -> pd.DataFrame:
    """Per (method, horizon, seed, focal behaviour) metrics of the methods family, where recorded."""
    records = []
    for it in items:
        res = results.get(it.cell.key)
        if it.family != "methods" or res is None or not res.metrics.by_behaviour:
            continue
        for group, m in res.metrics.by_behaviour.items():
            records.append(
                {
                    "label": it.label,
                    "horizon_s": it.cell.horizon / STEP_HZ,
                    "seed": it.cell.seed,
                    "group": group,
                }
                | {k: (np.nan if m.get(k) is None else m[k]) for k in ("count", *METRICS)}
            )
    return pd.DataFrame.from_records(records)


def _behaviour_table(df: pd.DataFrame, metric: str) -> str:
    """Markdown: a row per behaviour (with its count), a column per method, cells mean ± std over seeds."""
    labels = list(dict.fromkeys(df["label"]))
    stats = df.groupby(["group", "label"])[metric].agg(["mean", "std"])
    counts = df.groupby("group")["count"].max()
    lines = ["| behaviour | n | " + " | ".join(labels) + " |", "|---" * (len(labels) + 2) + "|"]
    for group in sorted(counts.index):
        cells = [
            _pm(stats.loc[(group, lb), "mean"], stats.loc[(group, lb), "std"])
            if (group, lb) in stats.index
            else "–"
            for lb in labels
        ]
        lines.append(f"| {group} | {int(counts[group])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summarise(df: pd.DataFrame, by: Sequence[str] = ("family", "label", "horizon_s")) -> pd.DataFrame:
    """Mean and sample std over seeds (std NaN with one seed), plus the seed count."""
    grouped = df.groupby(list(by), sort=False)
    out = grouped[list(METRICS)].agg(["mean", "std"])
    out.columns = [f"{m}_{stat}" for m, stat in out.columns]
    out["seeds"] = grouped["seed"].nunique()
    out["train_seconds"] = grouped["train_seconds"].mean()
    return out.reset_index()


def gains(full: pd.DataFrame) -> pd.DataFrame:
    """PCTP's relative gain (%) over each baseline, per horizon, mean/std over seeds."""
    columns = ["baseline", "horizon_s", "seeds", *(f"{m}_{s}" for m in GAIN_METRICS for s in ("mean", "std"))]
    if full.empty:
        return pd.DataFrame(columns=columns)
    methods = full[full["family"] == "methods"]
    cols = ["horizon_s", "seed", *GAIN_METRICS]
    ours = methods[methods["label"] == "pctp"][cols]
    records = []
    for base in dict.fromkeys(methods["label"]):
        if base == "pctp":
            continue
        theirs = methods[methods["label"] == base][cols]
        joined = ours.merge(theirs, on=["horizon_s", "seed"], suffixes=("", "_b"))  # paired by seed
        for h, g in joined.groupby("horizon_s"):
            rec: dict[str, Any] = {"baseline": base, "horizon_s": h, "seeds": len(g)}
            for m in GAIN_METRICS:
                b = g[f"{m}_b"].to_numpy()
                with np.errstate(divide="ignore", invalid="ignore"):
                    gain = np.where(b > 0, 100.0 * (b - g[m].to_numpy()) / b, np.nan)
                rec[f"{m}_mean"] = float(np.nanmean(gain)) if np.isfinite(gain).any() else np.nan
                rec[f"{m}_std"] = float(np.nanstd(gain, ddof=1)) if np.isfinite(gain).sum() > 1 else np.nan
            records.append(rec)
    return pd.DataFrame.from_records(records, columns=columns)


def _pm(mean: float, std: float, fmt: str = "{:.3f}") -> str:
    if mean is None or np.isnan(mean):
        return "–"
    text = fmt.format(mean)
    return text if std is None or np.isnan(std) else f"{text} ± {fmt.replace('+', '').format(std)}"


def _grid(
    summary: pd.DataFrame, metric: str, labels: Sequence[str], horizons: Sequence[float], fmt: str
) -> str:
    """Markdown: a row per label, a column per horizon, cells mean ± std."""
    lines = ["| | " + " | ".join(f"{h:g} s" for h in horizons) + " |", "|---" * (len(horizons) + 1) + "|"]
    idx = summary.set_index(["label", "horizon_s"])
    for label in labels:
        cells = []
        for h in horizons:
            if (label, h) in idx.index:
                r = idx.loc[(label, h)]
                cells.append(_pm(r[f"{metric}_mean"], r[f"{metric}_std"], fmt))
            else:
                cells.append("–")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def findings(
    summary: pd.DataFrame,
    gain: pd.DataFrame,
    metric: str = "brier_minFDE_6",
    spec: SweepSpec | None = None,
) -> list[str]:
    """Plain statements read off the numbers (no interpretation beyond the comparison), and what could
    not be computed because cells failed or a method is not in the spec."""
    out = []
    if summary.empty:
        return ["No cell finished: no metric, gain or ablation could be computed."]
    methods = summary[summary["family"] == "methods"]
    for h, g in methods.groupby("horizon_s"):
        g = g.dropna(subset=[f"{metric}_mean"])
        if g.empty:
            out.append(f"At {h:g} s no method has a finite {metric}.")
            continue
        best = g.loc[g[f"{metric}_mean"].idxmin()]
        out.append(f"At {h:g} s the lowest {metric} is {best['label']} ({best[f'{metric}_mean']:.3f} m).")
    if spec is not None:
        out += _not_computed(spec, methods)
    for base, g in gain.groupby("baseline", sort=False):
        g = g.sort_values("horizon_s")
        vals = g[f"{metric}_mean"].to_numpy()
        wins = int((vals > 0).sum())
        h0, h1 = g["horizon_s"].iloc[0], g["horizon_s"].iloc[-1]
        if len(vals) == 1:
            out.append(f"PCTP vs {base} at {h0:g} s: relative gain in {metric} {vals[0]:+.1f}%.")
            continue
        out.append(
            f"PCTP vs {base}: lower {metric} at {wins} of {len(vals)} horizons; the relative gain is "
            f"{vals[0]:+.1f}% at {h0:g} s and {vals[-1]:+.1f}% at {h1:g} s "
            f"({vals[-1] - vals[0]:+.1f} points from the shortest to the longest horizon)."
        )
    for family, what in (("schedules", "schedule"), ("ablations", "variant")):
        fam = summary[summary["family"] == family]
        for h, g in fam.groupby("horizon_s"):
            g = g.dropna(subset=[f"{metric}_mean"])
            if len(g) < 2:
                continue
            best = g.loc[g[f"{metric}_mean"].idxmin()]
            spread = g[f"{metric}_mean"].max() - g[f"{metric}_mean"].min()
            out.append(
                f"{what.capitalize()}s at {h:g} s: lowest {metric} with {best['label']} "
                f"({best[f'{metric}_mean']:.3f} m); best to worst spans {spread:.3f} m."
            )
    return out


def _not_computed(spec: SweepSpec, methods: pd.DataFrame) -> list[str]:
    """Statements naming the comparisons a missing method or failed cells left out."""
    out = []
    finished = set(methods["label"]) if not methods.empty else set()
    if "pctp" not in spec.methods:
        out.append("PCTP is not among the spec's methods: its gain over the baselines was not computed.")
    elif "pctp" not in finished:
        out.append(
            "No PCTP cell of the methods family finished: its gain over the baselines could not be computed."
        )
    if not set(spec.methods) - {"pctp"}:
        out.append("The spec has no baseline method: no gain could be computed.")
    for h in spec.horizons_s:
        at_h = set(methods[methods["horizon_s"] == h]["label"]) if not methods.empty else set()
        lost = [m for m in spec.methods if m not in at_h]
        if lost:
            out.append(
                f"At {h:g} s no finished cell for {', '.join(lost)}: left out of that horizon's comparison."
            )
    return out


@dataclass(frozen=True)
class _Report:
    """What every section builder reads: the spec, the finished cells' numbers and their summaries."""

    spec: SweepSpec
    spec_path: Path
    items: Sequence[PlanItem]
    results: dict[str, CellResult]
    failed: dict[str, str]
    out: Path
    df: pd.DataFrame  # results_frame: every (plan item, cut)
    full: pd.DataFrame  # the rows at each cell's own horizon
    summary: pd.DataFrame
    gain: pd.DataFrame
    runs: Path | None = None  # the cells' folders (their rows.parquet feed the paired sections)
    # the whole plan's cells (with budgets, beyond the headline budget's), and those with no result
    # in plan order, failed ones included
    planned: int = 0
    unfinished: tuple[str, ...] = ()

    @property
    def finished(self) -> int:
        return self.planned - len(self.unfinished)

    @property
    def horizons(self) -> list[float]:
        return sorted(set(self.full["horizon_s"])) if not self.full.empty else []

    @property
    def methods(self) -> pd.DataFrame:
        return self.summary[self.summary["family"] == "methods"] if not self.summary.empty else self.summary


def write_report(
    spec: SweepSpec,
    spec_path: Path,
    items: Sequence[PlanItem],
    results: dict[str, CellResult],
    out: Path,
    failed: dict[str, str] | None = None,
    runs: Path | None = None,
) -> Path:
    """Write every report file into ``out``; returns the path of ``report.md``. ``failed`` maps the
    keys of cells that raised to their error, listed in the report. With no finished cell the report
    holds only the header, the failures and the provenance. The cells' rows are read (and a damaged
    one refused) before any file of the report is written."""
    cached = cached_rows(items, runs) if runs is not None else {}  # read (and checked) once, here
    out.mkdir(parents=True, exist_ok=True)
    all_items = list(items)
    planned = {it.cell.key for it in all_items}
    items = headline_items(items, results)
    budget_results = results
    results = {it.cell.key: results[it.cell.key] for it in items if it.cell.key in results}
    df = results_frame(items, results)
    full = df[df["cut_s"] == df["horizon_s"]] if not df.empty else df
    r = _Report(
        spec, spec_path, items, results, dict(failed or {}), out, df, full,
        summarise(full) if not full.empty else pd.DataFrame(), gains(full), runs,
        len(planned),
        tuple(dict.fromkeys(it.cell.key for it in all_items if it.cell.key not in budget_results)),
    )  # fmt: skip
    if not df.empty:
        for name, frame in (("results.csv", df), ("summary.csv", r.summary), ("gains.csv", r.gain)):
            with atomic_path(out / name) as tmp:
                frame.to_csv(tmp, index=False, float_format="%.6f")
    sections: list[str] = []
    # every finished cell's rows go into the archive, so that the budget sections rebuild without
    # the cache too; the other sections read the headline cells' rows
    headline = {it.cell.key for it in items}
    archived = _archived_rows(
        all_items, budget_results, out, runs, cached, frozenset(budget_results.keys() - headline)
    )
    cell_rows = {k: v for k, v in archived.items() if k in headline}
    paired_lines, paired, gaps = (
        paired_sections(items, results, cell_rows, out, _reference_label(spec))
        if cell_rows
        else ([], None, None)
    )
    budget_lines = budget_sections(spec, all_items, budget_results, archived, out)
    for build in (
        _header_section,
        _failed_section,
        lambda r: _budget_reading_section(budget_lines, out),
        lambda r: _reading_section(paired, gaps),
        lambda r: budget_lines,
        lambda r: paired_lines,
        _convergence_section,
        _methods_section,
        _gain_section,
        _schedules_section,
        _ablations_section,
        _cuts_section,
        _first_second_section,
        _behaviour_section,
        _findings_section,
        _datasheet_section,
        _compute_section,
        _provenance_section,
    ):
        sections += build(r)
    return atomic_write(out / "report.md", "\n".join(sections))


def _archived_rows(
    items: Sequence[PlanItem],
    results: dict[str, CellResult],
    out: Path,
    runs: Path | None,
    cached: dict[str, pd.DataFrame],
    focal_only: frozenset[str] = frozenset(),
) -> dict[str, pd.DataFrame]:
    """The finished cells' rows, archived into the report (``pctp_sumo.sweep.archive``) and read
    back from it: the cache's rows (``cached``) where it has a cell, the archive's where it does not; with the
    cells' ``metrics.json`` and the invocation log beside them. The cells in ``focal_only`` (a budget
    study's smaller budgets, which only the budget sections read) keep their focal rows only."""
    keys = {it.cell.key for it in items} & set(results)
    archived = {k: v for k, v in archive.read_rows(out).items() if k in keys}
    merged = archived | {k: v for k, v in cached.items() if k in keys}
    if not merged:
        return {}
    merged = {k: v[v["is_focal"]].reset_index(drop=True) if k in focal_only else v for k, v in merged.items()}
    archive.write_rows(out, merged)
    log = runs / SWEEP_LOG_FILE if runs is not None else None
    archive.write_cells(out, {k: results[k] for k in keys}, log)
    return archive.read_rows(out)


def headline_items(items: Sequence[PlanItem], results: dict[str, dict[str, Any]]) -> list[PlanItem]:
    """The cells the report's other sections read: with budgets, those at the largest budget that has
    a finished cell (and the untrained methods); without, all."""
    budgets = [it.cell.budget for it in items if it.cell.budget]
    done = [it.cell.budget for it in items if it.cell.budget and it.cell.key in results]
    top = max(done or budgets or [0])
    return [it for it in items if it.cell.budget in (0, top)]


def _budget_reading_section(budget_lines: list[str], out: Path) -> list[str]:
    from pctp_sumo.sweep.budget_report import budget_reading

    gaps = out / "budget_gaps.csv"
    if not budget_lines or not gaps.is_file():
        return []
    lines = budget_reading(pd.read_csv(gaps))
    if not lines:
        return []
    return ["## Reading over the training budget", "", *[f"- {x}" for x in lines], ""]


def _reference_label(spec: SweepSpec) -> str:
    return "[" + ", ".join(map(str, spec.schedule)) + "]"


def _reading_section(paired: pd.DataFrame | None, gaps: pd.DataFrame | None) -> list[str]:
    lines = reading(paired, gaps) if paired is not None else []
    if not lines:
        return []
    return ["## Reading (only what the 95 % CIs support)", "", *[f"- {x}" for x in lines], ""]


def _convergence_section(r: _Report) -> list[str]:
    return convergence_sections(r.items, r.results, r.out)


def _datasheet_section(r: _Report) -> list[str]:
    """The datasheet of the data the cells used (``pctp-sumo stats``), made once into the report."""
    from pctp_sumo.data.manifest import has_manifest
    from pctp_sumo.stats.datasheet import run_stats

    data = Path(r.spec.data.path)
    sheet = r.out / "datasheet"
    if not (sheet / "datasheet.md").is_file():
        if not has_manifest(data):
            return []
        run_stats(data, sheet, progress=False)
    figs = sorted(p.name for p in sheet.glob("*.png"))
    return [
        "## The data",
        "",
        f"Datasheet of `{r.spec.data.path}` (`pctp-sumo stats {r.spec.data.path}`): "
        "[datasheet/datasheet.md](datasheet/datasheet.md).",
        "",
        *[f"![{f}](datasheet/{f})" for f in figs],
        "",
    ]


def _header_section(r: _Report) -> list[str]:
    spec = r.spec
    rows = f"{int(r.df['rows'].max())} " if not r.df.empty else ""
    return [
        f"# {spec.title}",
        "",
        f"Dataset `{spec.data.path}`, split `{spec.split}`, {rows}"
        f"{'scored' if spec.all_scored else 'focal'} agents per cell; preset `{spec.preset}`; "
        f"seeds {list(spec.seeds)}; PCTP pivot schedule {list(spec.schedule)} at {spec.schedule_horizon} "
        f"steps, scaled to each horizon with keep = {spec.schedule_scaling}; "
        f"{r.finished} of {r.planned} cells finished.",
        "",
        f"**Metric conventions.** {CONVENTIONS} Each model is trained at its own horizon; "
        "all horizons are cut from the same recorded scenarios.",
        "",
        "Values are mean ± sample std over seeds (no ± with one seed).",
        "",
    ]


def _failed_section(r: _Report) -> list[str]:
    lines = []
    if r.failed:
        lines += ["**Failed cells** (missing from the tables; a rerun retries them):", ""]
        lines += [f"- `{key}`: {msg}" for key, msg in r.failed.items()] + [""]
    pending = [k for k in r.unfinished if k not in r.failed]  # every budget's, not only the headline's
    if pending:
        lines += [
            f"**Not run yet** ({len(pending)} cells; the same command continues the study and rebuilds "
            "this report): " + ", ".join(f"`{k}`" for k in pending),
            "",
        ]
    return lines


def _methods_section(r: _Report) -> list[str]:
    methods = r.methods
    if methods.empty:
        return []
    plots.metric_vs_horizon(
        methods.fillna({c: 0.0 for c in methods.columns if c.endswith("_std")}),
        r.out / "metric_vs_horizon.png",
    )
    lines = ["## Methods across horizons", "", "![metric vs horizon](metric_vs_horizon.png)", ""]
    labels = list(dict.fromkeys(methods["label"]))
    for m in TABLE_METRICS:
        lines += [f"**{m}**", "", _grid(methods, m, labels, r.horizons, "{:.3f}"), ""]
    return lines


def _gain_section(r: _Report) -> list[str]:
    if r.gain.empty:
        return []
    plots.gain_vs_horizon(r.gain.fillna(0.0), r.out / "gain_vs_horizon.png")
    lines = [
        "## Relative gain of PCTP over each baseline",
        "",
        "`100 · (baseline − PCTP) / baseline`, per seed then averaged; positive = PCTP lower error.",
        "",
        "![gain vs horizon](gain_vs_horizon.png)",
        "",
    ]
    g = r.gain.rename(columns={"baseline": "label"})
    for m in GAIN_METRICS:
        lines += [
            f"**{m} gain (%)**",
            "",
            _grid(g, m, list(dict.fromkeys(g["label"])), r.horizons, "{:+.1f}"),
            "",
        ]
    return lines


def _family_section(r: _Report, family: str, title: str, png: str, explain: list[str]) -> list[str]:
    fam = r.summary[r.summary["family"] == family] if not r.summary.empty else r.summary
    if fam.empty:
        return []
    plots.grouped_bars(fam.fillna(0.0), r.out / png, title)
    labels = list(dict.fromkeys(fam["label"]))
    fam_h = sorted(set(fam["horizon_s"]))
    lines = [f"## {title}", "", f"![{family}]({png})", "", *explain]
    for m in PAIRED_METRICS:
        lines += [f"**{m}**", "", _grid(fam, m, labels, fam_h, "{:.3f}"), ""]
    return lines


def _schedules_section(r: _Report) -> list[str]:
    if r.df.empty:
        return []
    sched = r.df[r.df["family"] == "schedules"]
    labels = list(dict.fromkeys(sched["label"]))
    explain = [
        f"Schedules are given at {r.spec.schedule_horizon} steps and scaled to each horizon "
        f"(`scale_schedule`, keep = {r.spec.schedule_scaling}); the schedule actually trained:",
        "",
        _schedule_grid(sched, labels, sorted(set(sched["horizon_s"]))),
        "",
    ]
    return _family_section(r, "schedules", "Pivot schedule ablation (PCTP)", "schedules.png", explain)


def _ablations_section(r: _Report) -> list[str]:
    title = "Switch ablation: PP / MSP / PTP (PCTP)"
    return _family_section(r, "ablations", title, "ablations.png", [_switch_table(r.spec), ""])


def _cuts_section(r: _Report) -> list[str]:
    if r.df.empty:
        return []
    longest = max(r.horizons)
    cuts = r.df[(r.df["family"] == "methods") & (r.df["horizon_s"] == longest)]
    if cuts.empty:
        return []
    cut_summary = summarise(cuts, by=("label", "cut_s", "horizon_s"))
    plots.metric_vs_cut(cut_summary.fillna(0.0), r.out / "metric_vs_cut.png")
    return [
        f"## Inside the {longest:g} s models: error at each horizon cut",
        "",
        "![metric vs cut](metric_vs_cut.png)",
        "",
        "**minFDE_6 at each cut**",
        "",
        _grid(
            cut_summary.assign(horizon_s=cut_summary["cut_s"]),
            "minFDE_6",
            list(dict.fromkeys(cut_summary["label"])),
            sorted(set(cut_summary["cut_s"])),
            "{:.3f}",
        ),
        "",
    ]


def first_second(df: pd.DataFrame) -> pd.DataFrame:
    """Per (label, horizon): the min-over-modes error at 1 s (``minFDE_6`` at the 1 s cut), mean and std
    over seeds, and PCTP's mean over each method's (``pctp_over_this``: the first-second lag of pivot
    decoding; a ratio of seed means, not paired)."""
    one = df[(df["family"] == "methods") & np.isclose(df["cut_s"], 1.0)] if not df.empty else df
    if one.empty:
        return pd.DataFrame()
    out = summarise(one, by=("label", "horizon_s"))[
        ["label", "horizon_s", "minFDE_6_mean", "minFDE_6_std", "seeds"]
    ]
    pctp = out[out["label"] == "pctp"].set_index("horizon_s")["minFDE_6_mean"]
    out["pctp_over_this"] = [
        pctp.get(h, np.nan) / m if m > 0 else np.nan for h, m in zip(out["horizon_s"], out["minFDE_6_mean"])
    ]
    return out


def _first_second_section(r: _Report) -> list[str]:
    table = first_second(r.df)
    if table.empty:
        return []
    labels = list(dict.fromkeys(table["label"]))
    horizons = sorted(set(table["horizon_s"]))
    lines = [
        "## The first second",
        "",
        "Min-over-modes error at 1 s (m; `minFDE_6` at the 1 s cut of each cell's own horizon), mean ± "
        "std over seeds, and PCTP's mean over each method's (a ratio of seed means, not paired):",
        "",
        _grid(
            table.rename(columns={"minFDE_6_mean": "e_mean", "minFDE_6_std": "e_std"}),
            "e",
            labels,
            horizons,
            "{:.3f}",
        ),
        "",
        "| PCTP ÷ | " + " | ".join(f"{h:g} s" for h in horizons) + " |",
        "|---" * (len(horizons) + 1) + "|",
    ]
    idx = table.set_index(["label", "horizon_s"])["pctp_over_this"]
    for label in labels:
        if label == "pctp":
            continue
        cells = [
            f"{idx[(label, h)]:.2f}×" if (label, h) in idx.index and np.isfinite(idx[(label, h)]) else "–"
            for h in horizons
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    with atomic_path(r.out / "first_second.csv") as tmp:
        table.to_csv(tmp, index=False, float_format="%.6f")
    return [*lines, ""]


def _behaviour_section(r: _Report) -> list[str]:
    beh = behaviour_frame(r.items, r.results)
    if beh.empty:
        return []
    longest = max(r.horizons)
    beh = beh[beh["horizon_s"] == longest]
    if beh.empty:
        return []
    return [
        f"## By focal behaviour at {longest:g} s",
        "",
        "Few scenarios per behaviour: read these as indications, not results.",
        "",
        "**minFDE_6**",
        "",
        _behaviour_table(beh, "minFDE_6"),
        "",
        "**brier_minFDE_6**",
        "",
        _behaviour_table(beh, "brier_minFDE_6"),
        "",
    ]


def _findings_section(r: _Report) -> list[str]:
    lines = ["## What the numbers show", ""]
    return lines + [f"- {line}" for line in findings(r.summary, r.gain, spec=r.spec)] + [""]


def _compute_section(r: _Report) -> list[str]:
    methods = r.methods
    if methods.empty:
        return []
    lines = ["## Compute", "", "Mean training wall time per cell (seconds, from each run's log):", ""]
    seconds = methods.assign(t_mean=methods["train_seconds"], t_std=np.nan)
    labels = list(dict.fromkeys(methods["label"]))
    lines += [_grid(seconds, "t", labels, r.horizons, "{:.0f}"), ""]
    cells = {k: v for k, v in r.results.items() if k in {it.cell.key for it in r.items}}
    train_s = sum(v.train_seconds for v in cells.values())
    eval_s = sum(v.eval_seconds for v in cells.values())
    lines.append(
        f"Summed over the {len(cells)} finished cells: {train_s / 3600:.2f} h training + "
        f"{eval_s / 3600:.2f} h scoring (one process each; {r.spec.workers} ran side by side)."
    )
    log = read_sweep_log(r.runs) if r.runs is not None else None
    if log is None:
        log = read_sweep_log(r.out)  # the report's archived copy (a fresh clone)
    if log is not None and log.invocations:
        runs = log.invocations
        wall = sum(x["wall_seconds"] for x in runs)
        lines.append(
            f"Measured wall time of the sweep: {wall / 3600:.2f} h over {len(runs)} invocation(s) "
            f"on this machine ({os.cpu_count()} CPU cores)."
        )
    if log is not None and log.lost_earlier:
        lines.append(
            f"Part of the sweep's wall-time log ({SWEEP_LOG_FILE}) was unreadable: the invocations it "
            "lost are not counted above."
        )
    return lines + [""]


def _provenance_section(r: _Report) -> list[str]:
    spec, spec_path = r.spec, r.spec_path
    lines = ["## How this report was made", "", "```"]
    if spec.data.recipe:
        gen = f"pctp-sumo generate --recipe {spec.data.recipe} --out {spec.data.path}"
        gen += f" --scenarios {spec.data.scenarios}" if spec.data.scenarios else ""
        gen += f" --seed {spec.data.seed}" if spec.data.seed is not None else ""
        lines += [f"{gen}   # also run by the sweep when the dataset is missing"]
    lines += [f"pctp-sumo sweep {spec_path}", "```", "", f"Spec `{spec_path}`:", "", "```toml"]
    return lines + [
        spec_path.read_text().rstrip() if spec_path.is_file() else "(spec file not found)",
        "```",
        "",
    ]


def _schedule_grid(df: pd.DataFrame, labels: Sequence[str], horizons: Sequence[float]) -> str:
    lines = [
        "| given | " + " | ".join(f"{h:g} s" for h in horizons) + " |",
        "|---" * (len(horizons) + 1) + "|",
    ]
    for label in labels:
        cells = []
        for h in horizons:
            s = df[(df["label"] == label) & (df["horizon_s"] == h)]["schedule"]
            cells.append(f"`[{s.iloc[0].replace('-', ', ')}]`" if len(s) else "–")
        lines.append(f"| `{label}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _switch_table(spec: SweepSpec) -> str:
    lines = ["| variant | PP | MSP | PTP |", "|---|---|---|---|", "| full | ✓ | ✓ | ✓ |"]
    for a in spec.ablations:
        marks = ["✓" if on else "✗" for on in (a.use_pp, a.use_msp, a.use_ptp)]
        lines.append(f"| {a.name} | " + " | ".join(marks) + " |")
    return "\n".join(lines)
