"""The pivot-context A/B's report (``eval/reports/pivot_context``): PCTP with pivot-local context
(``pivot_context = "pivot"``, the sweep's ablation ``pivot_context``) against agent-centred context
(``full``), paired on the same scenes and seeds, with intervals that resample what is independent.

    pctp-sumo sweep eval/pivot_context.toml --report-to eval/reports/pivot_context/sweep
    python eval/pivot_context.py rows   --spec eval/pivot_context.toml   # per-row errors of each cell
    python eval/pivot_context.py report --spec eval/pivot_context.toml   # reading: OUT/reading.md

``rows`` copies each finished cell's focal rows (the sweep's ``rows.parquet``: brier-minFDE₆, minFDE₆,
minADE₆, with each scene's simulation run and window from the manifest) into ``rows/<cell>.parquet``
of the report folder, and its per-step (0.1 s) diagnostics (``metrics.json``, as ``pctp-sumo eval``
prints them) into ``steps/<cell>.json``. ``report`` reads only
those committed files, so a fresh clone rebuilds ``report.md``, ``paired.csv``, ``steps.csv`` and
``step_error.png`` without the cache.

Intervals (95 %, ``pctp_sumo.metrics.paired``), on the relative difference of means
(pivot − agent) / agent in %: the **run-clustered** paired bootstrap (simulation runs crossed with
seeds, every scene of a drawn run; rows first reduced to one per run, window and track) and the
**seed-level** t-interval over the per-seed gaps with its minimum detectable effect at 80 % power.
The reading uses whichever is wider and says which.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
REPLICATES = 4000
CONTROL, TREATED = "full", "pivot_context"
NAMES = {CONTROL: "agent", TREATED: "pivot"}
METRICS = ("brier_minFDE_6", "minFDE_6", "minADE_6")


def _cells(spec_path: Path):
    sys.path.insert(0, str(ROOT))
    from pctp_sumo.sweep.spec import load_spec, plan

    spec = load_spec(spec_path)
    items = [it for it in plan(spec) if it.family == "ablations"]
    return spec, items


def cmd_rows(args: argparse.Namespace) -> None:
    from pctp_sumo.fileio import atomic_path, atomic_write
    from pctp_sumo.sweep.paired_report import cached_rows, focal_rows
    from pctp_sumo.sweep.run import default_runs

    spec, items = _cells(args.spec)
    runs = default_runs(spec, args.spec)
    cells = cached_rows(items, runs)
    out = args.out
    (out / "rows").mkdir(parents=True, exist_ok=True)
    (out / "steps").mkdir(parents=True, exist_ok=True)
    for it in items:
        key = it.cell.key
        done = runs / key / "metrics.json"
        if not done.is_file():
            print(f"{key}: not finished", flush=True)
            continue
        rows = focal_rows(cells[key], METRICS)
        with atomic_path(out / "rows" / f"{key}.parquet") as tmp:
            rows.to_parquet(tmp, index=False)
        diag = json.loads(done.read_text())["step_diagnostics"]
        atomic_write(out / "steps" / f"{key}.json", json.dumps({"key": key, **diag}))
        print(f"{key}: {len(rows)} focal rows", flush=True)


def _load(out: Path, items) -> pd.DataFrame:
    frames = []
    for it in items:
        f = out / "rows" / f"{it.cell.key}.parquet"
        if f.is_file():
            df = pd.read_parquet(f)
            df["arm"], df["seed"], df["horizon_s"] = NAMES[it.label], it.cell.seed, it.cell.horizon / 10
            frames.append(df)
    if not frames:
        sys.exit(f"{out}/rows: no cell rows; run `python eval/pivot_context.py rows` first")
    return pd.concat(frames, ignore_index=True)


def paired_table(df: pd.DataFrame) -> pd.DataFrame:
    """pivot − agent per (horizon, metric), with the package's run-clustered and seed-level intervals."""
    from pctp_sumo.metrics.paired import bootstrap_paired, pair_rows

    out = []
    for h in sorted(df.horizon_s.unique()):
        sub = df[df.horizon_s == h]
        agent, pivot = sub[sub.arm == "agent"], sub[sub.arm == "pivot"]
        for metric in METRICS:
            d = bootstrap_paired(pair_rows(pivot, agent, metric), n_boot=REPLICATES)
            per_seed = [
                100 * (g_p[metric].mean() - g_a[metric].mean()) / g_a[metric].mean()
                for (_, g_p), (_, g_a) in zip(pivot.groupby("seed"), agent.groupby("seed"))
            ]
            out.append(
                {
                    "horizon_s": h,
                    "metric": metric,
                    "agent": d.mean_b,
                    "pivot": d.mean_a,
                    "gap_pct": d.pct,
                    "clustered_lo": d.pct_low,
                    "clustered_hi": d.pct_high,
                    "seed_gaps_pct": " / ".join(f"{g:+.1f}" for g in per_seed),
                    "seed_lo": d.pct_seed_low,
                    "seed_hi": d.pct_seed_high,
                    "mde_pct": d.pct_mde,
                    "reading": "run-clustered" if d.reading.value == "bootstrap" else "seed-level",
                    "excludes_zero": d.excludes_zero,
                    "rows": d.rows,
                    "runs": d.clusters,
                    "seeds": d.seeds,
                }
            )
    return pd.DataFrame(out)


def steps_table(out: Path, items) -> pd.DataFrame:
    frames = []
    for it in items:
        f = out / "steps" / f"{it.cell.key}.json"
        if f.is_file():
            d = json.loads(f.read_text())
            frames.append(
                pd.DataFrame(
                    {
                        "horizon_s": it.cell.horizon / 10,
                        "arm": NAMES[it.label],
                        "seed": it.cell.seed,
                        "t_s": d["t_s"],
                        "min_over_modes_m": d["min_over_modes_m"],
                        "best_mode_m": d["best_mode_m"],
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def plot_steps(steps: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hs = sorted(steps.horizon_s.unique())
    fig, axes = plt.subplots(2, len(hs), figsize=(5.5 * len(hs), 7), squeeze=False)
    for j, h in enumerate(hs):
        sub = steps[steps.horizon_s == h]
        mean = sub.groupby(["arm", "t_s"]).min_over_modes_m.mean().unstack(0)
        for arm, colour in (("agent", "tab:blue"), ("pivot", "tab:orange")):
            for _, g in sub[sub.arm == arm].groupby("seed"):
                axes[0, j].plot(g.t_s, g.min_over_modes_m, color=colour, lw=0.6, alpha=0.35)
            axes[0, j].plot(mean.index, mean[arm], color=colour, lw=2, label=f"{arm} (mean of seeds)")
        rel = 100 * (mean["pivot"] - mean["agent"]) / mean["agent"]
        axes[1, j].axhline(0, color="grey", lw=0.8)
        axes[1, j].plot(rel.index, rel.values, color="black")
        axes[0, j].set_title(f"{h:g} s: min-over-modes error per 0.1 s step")
        axes[0, j].set_ylabel("error (m)")
        axes[1, j].set_ylabel("pivot − agent (% of agent)")
        axes[1, j].set_xlabel("time into the future (s)")
        axes[0, j].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


def _fmt_row(r: pd.Series) -> str:
    return (
        f"| {r.horizon_s:g} s | {r.metric} | {r.agent:.3f} | {r.pivot:.3f} | {r.gap_pct:+.1f} % | "
        f"[{r.clustered_lo:+.1f}, {r.clustered_hi:+.1f}] | {r.seed_gaps_pct} | "
        f"[{r.seed_lo:+.1f}, {r.seed_hi:+.1f}] | "
        f"{r.mde_pct:.1f} | {r.reading} |"
    )


def cmd_report(args: argparse.Namespace) -> None:
    spec, items = _cells(args.spec)
    out = args.out
    df = _load(out, items)
    table = paired_table(df)
    table.to_csv(out / "paired.csv", index=False, float_format="%.4f")
    steps = steps_table(out, items)
    steps.to_csv(out / "steps.csv", index=False, float_format="%.4f")
    plot_steps(steps, out / "step_error.png")
    notes = args.notes or out / "reading.md"
    text = notes.read_text() if notes.is_file() else ""
    lines = [
        f"# {spec.title}",
        "",
        "Built by `python eval/pivot_context.py report --spec eval/pivot_context.toml` from the committed",
        "`rows/` and `steps/` of this folder (the sweep's own report, with its scene-level intervals and",
        "learning curves, is in `sweep/`).",
        "",
        text,
        "## Paired differences (pivot − agent)",
        "",
        "Gap: relative difference of the means over the scenes both arms scored, all seeds pooled.",
        "Run-clustered: paired bootstrap over simulation runs × seeds (95 %). Seed-level: per-seed gaps",
        "and their t-interval (df = seeds − 1). MDE: minimum detectable effect at 80 % power from the",
        "per-seed spread. The reading uses the wider interval (last column). Negative = pivot context",
        "better.",
        "",
        "| horizon | metric | agent | pivot | gap | run-clustered CI | seed gaps | seed-level CI | MDE (%) "
        "| read on |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *[_fmt_row(r) for _, r in table.iterrows()],
        "",
        "## Per-step error (0.1 s)",
        "",
        "![per-step error](step_error.png)",
        "",
        "Min-over-modes error per step, mean of seeds (thin: each seed), and pivot's relative gap; the",
        "numbers are in `steps.csv`. At each whole second (mean of seeds, m):",
        "",
    ]
    for h in sorted(steps.horizon_s.unique()):
        sub = steps[(steps.horizon_s == h) & ((steps.t_s * 10).round() % 10 == 0)]
        mean = sub.groupby(["t_s", "arm"]).min_over_modes_m.mean().unstack(1)
        lines += [
            f"{h:g} s: " + ", ".join(f"{t:g} s {r.agent:.2f} / {r.pivot:.2f}" for t, r in mean.iterrows()),
            "",
        ]
    per_arm = df.groupby(["horizon_s", "arm"]).seed.nunique().to_dict()
    lines += [f"Cells: {per_arm} seeds per (horizon, arm).", ""]
    (out / "report.md").write_text("\n".join(lines))
    print(table.to_string())
    print(f"report: {out / 'report.md'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cmd", choices=["rows", "report"])
    ap.add_argument("--spec", type=Path, default=ROOT / "eval" / "pivot_context.toml")
    ap.add_argument("--out", type=Path, default=ROOT / "eval" / "reports" / "pivot_context")
    ap.add_argument(
        "--notes", type=Path, default=None, help="markdown put before the tables (default: OUT/reading.md)"
    )
    args = ap.parse_args()
    (cmd_rows if args.cmd == "rows" else cmd_report)(args)


if __name__ == "__main__":
    main()
