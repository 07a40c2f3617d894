"""The PCTP A/B (``eval/reports/pctp_ab``): new PCTP (at the model defaults, with the former
finest-heaviest loss weights, and with interpolated segments) vs reference-style PCTP vs the
QCNet-style decoder under one budget, scored with paired per-scene differences and bootstrap CIs
over scenes and seeds.

    pctp-sumo generate --recipe eval/pctp_ab/ab12s.toml --out DATA --workers 2
    python eval/pctp_ab.py cell  --data DATA --runs RUNS --method pctp --horizon 60 --seed 0
    python eval/pctp_ab.py report --runs RUNS --out eval/reports/pctp_ab

``cell`` trains one (method, horizon, seed) with ``eval/pctp_ab/<method>.toml``, scores it on the test
split exactly as ``pctp-sumo eval`` does (metrics.csv/json with the step diagnostics, printed), and
keeps per-row metrics (rows.csv) and its cost (cell.json). A finished cell is skipped; an unfinished
one is restarted. ``report`` pairs the rows of every method with the same (horizon, seed, scene),
bootstraps the mean difference over scenes and seeds (both resampled with replacement), and writes
report.md, results.csv (one row per cell), differences.csv and the PNGs.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
CONFIGS = HERE / "pctp_ab"
METHODS = ("pctp", "pctp_finest", "pctp_interp", "pctp_reference", "qcnet")
LABELS = {
    "pctp": "new PCTP",
    "pctp_finest": "new PCTP, finest-heaviest",
    "pctp_interp": "new PCTP, interpolated segments",
    "pctp_reference": "reference-style PCTP",
    "qcnet": "QCNet-style",
}
PAIRS = (
    ("pctp", "qcnet"),
    ("pctp", "pctp_finest"),
    ("pctp_finest", "qcnet"),
    ("pctp_interp", "pctp"),
    ("pctp_interp", "qcnet"),
    ("pctp", "pctp_reference"),
    ("pctp_reference", "qcnet"),
)
METRICS = ("brier_minFDE_6", "minFDE_6", "minADE_6", "err_1s_min", "spread_1s")
BOOT = 2000


def cell_dir(runs: Path, method: str, horizon: int, seed: int) -> Path:
    return runs / f"h{horizon:03d}-{method}-seed{seed}"


def run_cell(data: Path, runs: Path, method: str, horizon: int, seed: int, configs: Path = CONFIGS) -> None:
    from pctp_sumo.evaluation.run_eval import evaluate_predictions, format_step_diagnostics
    from pctp_sumo.metrics import terminal_summary
    from pctp_sumo.metrics.av2 import row_metrics
    from pctp_sumo.training import predict, train

    out = cell_dir(runs, method, horizon, seed)
    if (out / "cell.json").is_file():
        print(f"{out.name}: done, skipped")
        return
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t0, c0 = time.perf_counter(), time.process_time()
    train(data, configs / f"{method}.toml", out / "run", horizon=horizon, seed=seed, progress=False)
    t1, c1 = time.perf_counter(), time.process_time()
    preds = predict(out / "run", split="test", data=data)
    res = evaluate_predictions(
        preds, out / "metrics.csv", None, meta={"run": str(out / "run"), "split": "test"}
    )
    t2, c2 = time.perf_counter(), time.process_time()
    print(f"{out.name} on test: {len(preds)} focal agents")
    print(terminal_summary(res.table))
    print(format_step_diagnostics(json.loads(res.json_path.read_text())["step_diagnostics"]))
    r6 = row_metrics(preds.loc, preds.prob, preds.target, preds.target_valid, ks=(6,))[6]
    dist = np.linalg.norm(preds.loc - preds.target[:, None], axis=-1)  # (S, K, F)
    at1 = preds.loc[:, :, 9]
    rows = pd.DataFrame(
        {
            "scenario_id": preds.scenario_ids,
            "track_id": preds.track_ids,
            "brier_minFDE_6": r6.brier_fde,
            "minFDE_6": r6.fde,
            "minADE_6": r6.ade,
            "err_1s_min": np.where(preds.target_valid[:, 9], dist[:, :, 9].min(1), np.nan),
            "spread_1s": np.linalg.norm(at1 - at1.mean(1, keepdims=True), axis=-1).mean(1),
        }
    )
    rows.to_csv(out / "rows.csv", index=False, float_format="%.5f")
    log = pd.read_csv(out / "run" / "log.csv")
    cost = {
        "method": method,
        "horizon": horizon,
        "seed": seed,
        "train_wall_s": t1 - t0,
        "train_cpu_s": c1 - c0,
        "eval_wall_s": t2 - t1,
        "eval_cpu_s": c2 - c1,
        "steps": int(log["step"].iloc[-1]),
        "train_clipped": float(log["train_clipped"].iloc[-1]) if "train_clipped" in log else None,
    }
    (out / "cell.json").write_text(json.dumps(cost, indent=2))
    print(f"{out.name}: train {t1 - t0:.0f} s, eval {t2 - t1:.0f} s")


def _bootstrap(diff: np.ndarray, base: np.ndarray, rng: np.random.Generator) -> tuple[float, ...]:
    """diff, base (seeds, scenes) → (mean diff, CI low, CI high, mean % vs base, % CI low, % CI high),
    from the package's two-way bootstrap (``pctp_sumo.metrics.paired``; one focal agent per scene)."""
    from pctp_sumo.metrics.paired import PairedRows, bootstrap_paired

    ok = np.isfinite(diff).all(0) & np.isfinite(base).all(0)
    a, b = (diff + base)[:, ok], base[:, ok]
    pairs = PairedRows(a, b, np.arange(a.shape[1]), [str(i) for i in range(a.shape[1])], list(range(len(a))))
    d = bootstrap_paired(pairs, n_boot=BOOT, seed=int(rng.integers(2**31)))
    return d.diff, d.ci_low, d.ci_high, d.pct, d.pct_low, d.pct_high


def _load(runs: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, cells = [], []
    for d in sorted(runs.glob("h*-seed*")):
        if not (d / "cell.json").is_file():
            continue
        info = json.loads((d / "cell.json").read_text())
        r = pd.read_csv(d / "rows.csv", dtype={"scenario_id": str, "track_id": str})
        rows.append(r.assign(method=info["method"], horizon=info["horizon"], seed=info["seed"]))
        diag = json.loads((d / "metrics.json").read_text())
        sd = diag["step_diagnostics"]
        info.update(
            {
                "test_rows": diag["rows"],
                "brier_minFDE_6": diag["metrics"]["brier_minFDE_6"],
                "minFDE_6": diag["metrics"]["minFDE_6"],
                "minADE_6": diag["metrics"]["minADE_6"],
                "eval_err_1s_min": sd["min_over_modes_m"][9],
                "eval_err_1s_best": sd["best_mode_m"][9],
                "eval_spread_1s": sd["mode_spread_m"]["1"],
                "per_step_min": sd["min_over_modes_m"],
            }
        )
        cells.append(info)
    return pd.concat(rows, ignore_index=True), pd.DataFrame(cells)


def report(runs: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, cells = _load(runs)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    horizons = sorted(set(cells["horizon"]))
    diffs = []
    for h in horizons:
        seeds = sorted(set(cells[cells["horizon"] == h]["seed"]))
        for a, b in PAIRS:
            ra = rows[(rows["method"] == a) & (rows["horizon"] == h)]
            rb = rows[(rows["method"] == b) & (rows["horizon"] == h)]
            if ra.empty or rb.empty:
                continue
            key = ["seed", "scenario_id", "track_id"]
            m = ra.merge(rb, on=key, suffixes=("_a", "_b"))
            common = sorted(set(m["seed"]))
            for metric in METRICS:
                piv_a = m.pivot(index="seed", columns="scenario_id", values=f"{metric}_a").loc[common]
                piv_b = m.pivot(index="seed", columns="scenario_id", values=f"{metric}_b").loc[common]
                stats = _bootstrap((piv_a - piv_b).to_numpy(), piv_b.to_numpy(), rng)
                diffs.append(
                    dict(zip(("mean_diff", "ci_low", "ci_high", "pct", "pct_low", "pct_high"), stats))
                    | {"horizon_s": h / 10, "a": a, "b": b, "metric": metric, "seeds": len(common)}
                    | {"scenes": piv_a.shape[1], "all_seeds": seeds == common}
                )
    diffs = pd.DataFrame(diffs)
    keep = [c for c in cells.columns if c != "per_step_min"]
    cells[keep].sort_values(["horizon", "method", "seed"]).to_csv(out / "results.csv", index=False)
    diffs.to_csv(out / "differences.csv", index=False, float_format="%.4f")
    # per-step min-over-modes error, mean over seeds
    fig, axes = plt.subplots(1, len(horizons), figsize=(5.5 * len(horizons), 4), squeeze=False)
    for ax, h in zip(axes[0], horizons):
        for method in METHODS:
            c = cells[(cells["horizon"] == h) & (cells["method"] == method)]
            if c.empty:
                continue
            curve = np.nanmean(
                np.array([[np.nan if v is None else v for v in s] for s in c["per_step_min"]]), 0
            )
            ax.plot(np.arange(1, h + 1) / 10, curve, label=LABELS[method])
        ax.set(title=f"{h / 10:g} s horizon", xlabel="time (s)", ylabel="min-over-modes error (m)")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "per_step_error.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(1, len(horizons), figsize=(5.5 * len(horizons), 4), squeeze=False)
    for ax, h in zip(axes[0], horizons):
        sub = diffs[(diffs["horizon_s"] == h / 10) & (diffs["metric"] != "spread_1s")]
        labels, y = [], 0
        for (a, b), grp in sub.groupby(["a", "b"], sort=False):
            for r in grp.itertuples():
                ax.errorbar(r.pct, y, xerr=[[r.pct - r.pct_low], [r.pct_high - r.pct]], fmt="o", capsize=3)
                labels.append(f"{r.metric}: {a} vs {b}")
                y += 1
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(range(len(labels)), labels, fontsize=7)
        ax.set(title=f"{h / 10:g} s: paired difference, % of B (95 % CI)", xlabel="% (negative: A better)")
    fig.tight_layout()
    fig.savefig(out / "differences.png", dpi=120)
    plt.close(fig)
    (out / "summary.md").write_text(_summary(cells, diffs))
    print(f"wrote {out}")


def _summary(cells: pd.DataFrame, diffs: pd.DataFrame) -> str:
    """The numeric tables of report.md (the prose is written by hand around them)."""
    lines = [
        "| horizon | method | cells | brier-minFDE6 | minFDE6 | minADE6 | 1 s min-over-modes | "
        "1 s mode spread | clipped steps | train CPU s / cell |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (h, method), c in cells.groupby(["horizon", "method"]):

        def ms(col: str, c: pd.DataFrame = c) -> str:
            return f"{c[col].mean():.3f} ± {c[col].std(ddof=1):.3f}" if len(c) > 1 else f"{c[col].mean():.3f}"

        lines.append(
            f"| {h / 10:g} s | {LABELS[method]} | {len(c)} | {ms('brier_minFDE_6')} | {ms('minFDE_6')} | "
            f"{ms('minADE_6')} | {ms('eval_err_1s_min')} | {ms('eval_spread_1s')} | "
            f"{100 * c['train_clipped'].mean():.0f} % | {c['train_cpu_s'].mean():.0f} |"
        )
    lines += [
        "",
        "| horizon | A − B | metric | mean diff (m) | 95 % CI | % of B | 95 % CI (%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in diffs.itertuples():
        lines.append(
            f"| {r.horizon_s:g} s | {LABELS[r.a]} − {LABELS[r.b]} | {r.metric} | {r.mean_diff:+.3f} | "
            f"[{r.ci_low:+.3f}, {r.ci_high:+.3f}] | {r.pct:+.1f} | [{r.pct_low:+.1f}, {r.pct_high:+.1f}] |"
        )
    total = cells["train_wall_s"].sum() + cells["eval_wall_s"].sum()
    cpu = cells["train_cpu_s"].sum() + cells["eval_cpu_s"].sum()
    lines += [
        "",
        f"Cost: {len(cells)} cells, {total / 60:.1f} min of wall time summed over cells "
        f"({cpu / 60:.1f} CPU-min; two cells ran side by side, one thread each).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("cell")
    c.add_argument("--data", type=Path, required=True)
    c.add_argument("--runs", type=Path, required=True)
    c.add_argument("--method", choices=METHODS, required=True)
    c.add_argument("--horizon", type=int, required=True)
    c.add_argument("--seed", type=int, required=True)
    c.add_argument(
        "--configs",
        type=Path,
        default=CONFIGS,
        help="folder of <method>.toml (e.g. eval/pctp_ab/study_budget)",
    )
    r = sub.add_parser("report")
    r.add_argument("--runs", type=Path, required=True)
    r.add_argument("--out", type=Path, default=Path("eval/reports/pctp_ab"))
    args = ap.parse_args()
    if args.cmd == "cell":
        run_cell(args.data, args.runs, args.method, args.horizon, args.seed, args.configs)
    else:
        report(args.runs, args.out)


if __name__ == "__main__":
    sys.exit(main())
