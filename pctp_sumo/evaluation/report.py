"""The sweep report: ``report.md`` with tables (mean ± std over seeds), the relative gain of PCTP over
each baseline, the schedule and switch ablations, PNG plots, and the numbers as CSV.

Files in the report folder:
- ``results.csv``: one row per (family, label, horizon, seed, cut) — every number the report uses;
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
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.evaluation import plots
from pctp_sumo.evaluation.horizons import metric_columns
from pctp_sumo.evaluation.metrics import STEP_HZ
from pctp_sumo.evaluation.run_eval import CONVENTIONS
from pctp_sumo.evaluation.sweep import PlanItem, SweepSpec, schedule_label

TABLE_METRICS = ("minADE_6", "minFDE_6", "brier_minFDE_6", "MR_6", "minADE_1", "minFDE_1")
GAIN_METRICS = ("minADE_6", "minFDE_6", "brier_minFDE_6", "MR_6")
METRICS = metric_columns()


def results_frame(items: Sequence[PlanItem], results: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """Every finished (plan item, cut) as a row."""
    records = []
    for it in items:
        res = results.get(it.cell.key)
        if res is None:
            continue
        for cut, metrics in res["by_cut"].items():
            records.append(
                {
                    "family": it.family,
                    "label": it.label,
                    "method": it.cell.method,
                    "horizon_s": it.cell.horizon / STEP_HZ,
                    "schedule": schedule_label(it.cell.schedule) if it.cell.method == "pctp" else "",
                    "seed": it.cell.seed,
                    "cut_s": int(cut) / STEP_HZ,
                    "rows": res["rows"],
                    "train_seconds": res["train_seconds"],
                    "key": it.cell.key,
                    **{m: metrics.get(m, np.nan) for m in METRICS},
                }
            )
    return pd.DataFrame.from_records(records)


def behaviour_frame(items: Sequence[PlanItem], results: dict[str, dict[str, Any]]) -> pd.DataFrame:
    """Per (method, horizon, seed, focal behaviour) metrics of the methods family, where recorded."""
    records = []
    for it in items:
        res = results.get(it.cell.key) or {}
        if it.family != "methods" or "by_behaviour" not in res:
            continue
        for group, m in res["by_behaviour"].items():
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
    return pd.DataFrame.from_records(records)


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


def findings(summary: pd.DataFrame, gain: pd.DataFrame, metric: str = "brier_minFDE_6") -> list[str]:
    """Plain statements read off the numbers (no interpretation beyond the comparison)."""
    out = []
    methods = summary[summary["family"] == "methods"]
    for h, g in methods.groupby("horizon_s"):
        best = g.loc[g[f"{metric}_mean"].idxmin()]
        out.append(f"At {h:g} s the lowest {metric} is {best['label']} ({best[f'{metric}_mean']:.3f} m).")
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
            if len(g) < 2:
                continue
            best = g.loc[g[f"{metric}_mean"].idxmin()]
            spread = g[f"{metric}_mean"].max() - g[f"{metric}_mean"].min()
            out.append(
                f"{what.capitalize()}s at {h:g} s: lowest {metric} with {best['label']} "
                f"({best[f'{metric}_mean']:.3f} m); best to worst spans {spread:.3f} m."
            )
    return out


def write_report(
    spec: SweepSpec,
    spec_path: Path,
    items: Sequence[PlanItem],
    results: dict[str, dict[str, Any]],
    out: Path,
    failed: dict[str, str] | None = None,
) -> Path:
    """Write every report file into ``out``; returns the path of ``report.md``. ``failed`` maps the
    keys of cells that raised to their error, listed in the report."""
    out.mkdir(parents=True, exist_ok=True)
    df = results_frame(items, results)
    if df.empty:
        raise ValueError("no finished cells")
    full = df[df["cut_s"] == df["horizon_s"]]
    summary = summarise(full)
    gain = gains(full)
    for name, frame in (("results.csv", df), ("summary.csv", summary), ("gains.csv", gain)):
        tmp = out / f".{name}.tmp"
        frame.to_csv(tmp, index=False, float_format="%.6f")
        os.replace(tmp, out / name)

    horizons = sorted(set(full["horizon_s"]))
    sections = [f"# {spec.title}", ""]
    n_cells = len({it.cell.key for it in items})
    sections += [
        f"Dataset `{spec.data.path}`, split `{spec.split}`, {int(df['rows'].max())} "
        f"{'scored' if spec.all_scored else 'focal'} agents per cell; preset `{spec.preset}`; "
        f"seeds {list(spec.seeds)}; PCTP pivot schedule {list(spec.schedule)} at {spec.schedule_horizon} "
        f"steps, scaled to each horizon with keep = {spec.schedule_scaling}; "
        f"{len(results)} of {n_cells} cells finished.",
        "",
        f"**Metric conventions.** {CONVENTIONS} Each model is trained at its own horizon; "
        "all horizons are cut from the same recorded scenarios.",
        "",
        "Values are mean ± sample std over seeds (no ± with one seed).",
        "",
    ]
    if failed:
        sections += ["**Failed cells** (missing from the tables; a rerun retries them):", ""]
        sections += [f"- `{key}`: {msg}" for key, msg in failed.items()] + [""]
    methods = summary[summary["family"] == "methods"]
    if not methods.empty:
        plots.metric_vs_horizon(
            methods.fillna({c: 0.0 for c in methods.columns if c.endswith("_std")}),
            out / "metric_vs_horizon.png",
        )
        sections += ["## Methods across horizons", "", "![metric vs horizon](metric_vs_horizon.png)", ""]
        method_labels = list(dict.fromkeys(methods["label"]))
        for m in TABLE_METRICS:
            fmt = "{:.3f}"
            sections += [f"**{m}**", "", _grid(methods, m, method_labels, horizons, fmt), ""]
    if not gain.empty:
        plots.gain_vs_horizon(gain.fillna(0.0), out / "gain_vs_horizon.png")
        sections += [
            "## Relative gain of PCTP over each baseline",
            "",
            "`100 · (baseline − PCTP) / baseline`, per seed then averaged; positive = PCTP lower error.",
            "",
            "![gain vs horizon](gain_vs_horizon.png)",
            "",
        ]
        g = gain.rename(columns={"baseline": "label"})
        for m in GAIN_METRICS:
            sections += [
                f"**{m} gain (%)**",
                "",
                _grid(g, m, list(dict.fromkeys(g["label"])), horizons, "{:+.1f}"),
                "",
            ]
    for family, title, png in (
        ("schedules", "Pivot schedule ablation (PCTP)", "schedules.png"),
        ("ablations", "Switch ablation: PP / MSP / PTP (PCTP)", "ablations.png"),
    ):
        fam = summary[summary["family"] == family]
        if fam.empty:
            continue
        plots.grouped_bars(fam.fillna(0.0), out / png, title)
        labels = list(dict.fromkeys(fam["label"]))
        fam_h = sorted(set(fam["horizon_s"]))
        sections += [f"## {title}", "", f"![{family}]({png})", ""]
        if family == "schedules":
            sections += [
                f"Schedules are given at {spec.schedule_horizon} steps and scaled to each horizon "
                f"(`scale_schedule`, keep = {spec.schedule_scaling}); the schedule actually trained:",
                "",
                _schedule_grid(df[df["family"] == "schedules"], labels, fam_h),
                "",
            ]
        else:
            sections += [_switch_table(spec), ""]
        for m in ("brier_minFDE_6", "minFDE_6", "minADE_6", "MR_6"):
            sections += [f"**{m}**", "", _grid(fam, m, labels, fam_h, "{:.3f}"), ""]
    longest = max(horizons)
    cuts = df[(df["family"] == "methods") & (df["horizon_s"] == longest)]
    if not cuts.empty:
        cut_summary = summarise(cuts, by=("label", "cut_s", "horizon_s"))
        plots.metric_vs_cut(cut_summary.fillna(0.0), out / "metric_vs_cut.png")
        sections += [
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
    beh = behaviour_frame(items, results)
    if not beh.empty:
        beh = beh[beh["horizon_s"] == longest]
        sections += [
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
    sections += ["## What the numbers show", ""]
    sections += [f"- {line}" for line in findings(summary, gain)] + [""]
    if not methods.empty:
        sections += ["## Compute", "", "Mean training wall time per cell (seconds, from each run's log):", ""]
        seconds = methods.assign(t_mean=methods["train_seconds"], t_std=np.nan)
        sections += [_grid(seconds, "t", method_labels, horizons, "{:.0f}"), ""]
    sections += ["## How this report was made", "", "```"]
    if spec.data.recipe:
        gen = f"pctp-sumo generate --recipe {spec.data.recipe} --out {spec.data.path}"
        gen += f" --scenarios {spec.data.scenarios}" if spec.data.scenarios else ""
        gen += f" --seed {spec.data.seed}" if spec.data.seed is not None else ""
        sections += [f"{gen}   # also run by the sweep when the dataset is missing"]
    sections += [f"pctp-sumo sweep {spec_path}", "```", "", f"Spec `{spec_path}`:", "", "```toml"]
    sections += [
        spec_path.read_text().rstrip() if spec_path.is_file() else "(spec file not found)",
        "```",
        "",
    ]
    path = out / "report.md"
    tmp = out / ".report.md.tmp"
    tmp.write_text("\n".join(sections))
    os.replace(tmp, path)
    return path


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
