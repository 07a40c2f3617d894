"""The training-settings grid's report (``eval/reports/tuning``): PCTP and the QCNet-style decoder,
each at every point of the same batch × learning-rate grid, trained on long12s and scored on its
``dev`` split, so that each decoder is compared at its own best settings with the same tuning effort.

    for s in eval/tuning/tune_*.toml; do pctp-sumo sweep "$s"; done
    python eval/tuning.py rows     # per-row errors and costs of each cell, into OUT/rows and OUT/cells.csv
    python eval/tuning.py report   # OUT/report.md (and grid.csv, pairs.csv) from those files alone

``rows`` copies each finished cell's focal rows (the sweep's ``rows.parquet``, with each scene's
simulation run and window from the manifest) into ``rows/<grid point>-<cell>.parquet`` and its
measured training seconds into ``cells.csv``. ``report`` reads only those committed files, so a fresh
clone rebuilds the report without the cache.

The pick per decoder is the grid point with the lowest mean dev brier-minFDE₆ over seeds. Beside it,
the paired difference of the runner-up against the pick (the same scenes and seeds) with the
run-clustered bootstrap and the seed-level t-interval (``pctp_sumo.metrics.paired``): whether the
grid resolves the choice at all.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
GRID = sorted((ROOT / "eval" / "tuning").glob("tune_*.toml"))
METRIC = "brier_minFDE_6"
METRICS = ("brier_minFDE_6", "minFDE_6", "minADE_6")
NAMES = {"pctp": "PCTP", "qcnet": "QCNet-style"}
REPLICATES = 4000


def _grid():
    """(grid point name, spec, its trained cells) for every spec of the grid."""
    sys.path.insert(0, str(ROOT))
    from pctp_sumo.sweep.spec import load_spec, plan

    for path in GRID:
        spec = load_spec(path)
        yield (
            path.stem.removeprefix("tune_"),
            path,
            spec,
            [it for it in plan(spec) if it.cell.method in NAMES],
        )


def cmd_rows(args: argparse.Namespace) -> None:
    import json

    from pctp_sumo.fileio import atomic_path, atomic_write
    from pctp_sumo.sweep.paired_report import cached_rows, focal_rows
    from pctp_sumo.sweep.run import default_runs

    out = args.out
    (out / "rows").mkdir(parents=True, exist_ok=True)
    costs = []
    for point, path, spec, items in _grid():
        runs = default_runs(spec, path)
        cells = cached_rows(items, runs)
        for it in items:
            key = it.cell.key
            done = runs / key / "metrics.json"
            if not done.is_file():
                print(f"{point} {key}: not finished", flush=True)
                continue
            rows = focal_rows(cells[key], METRICS)
            with atomic_path(out / "rows" / f"{point}-{key}.parquet") as tmp:
                rows.to_parquet(tmp, index=False)
            m = json.loads(done.read_text())
            costs.append(
                {
                    "point": point,
                    "key": key,
                    "method": it.cell.method,
                    "seed": it.cell.seed,
                    "batch_size": spec.train["batch_size"],
                    "lr": spec.train["lr"],
                    "steps": m["steps"],
                    "train_seconds": m["train_seconds"],
                }
            )
            print(f"{point} {key}: {len(rows)} focal rows", flush=True)
    atomic_write(out / "cells.csv", pd.DataFrame(costs).to_csv(index=False))


def _load(out: Path) -> pd.DataFrame:
    cells = pd.read_csv(out / "cells.csv")
    frames = []
    for c in cells.itertuples():
        df = pd.read_parquet(out / "rows" / f"{c.point}-{c.key}.parquet")
        df["point"], df["method"], df["seed"] = c.point, c.method, c.seed
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def _paired(df: pd.DataFrame, a: tuple[str, str], b: tuple[str, str]) -> dict:
    """(method, point) a − (method, point) b on brier-minFDE₆, both intervals."""
    from pctp_sumo.metrics.paired import bootstrap_paired, pair_rows

    rows_a = df[(df.method == a[0]) & (df.point == a[1])]
    rows_b = df[(df.method == b[0]) & (df.point == b[1])]
    d = bootstrap_paired(pair_rows(rows_a, rows_b, METRIC), n_boot=REPLICATES)
    return {
        "a": f"{NAMES[a[0]]} {a[1]}",
        "b": f"{NAMES[b[0]]} {b[1]}",
        "gap_pct": d.pct,
        "clustered": f"[{d.pct_low:+.1f}, {d.pct_high:+.1f}]",
        "seed_level": f"[{d.pct_seed_low:+.1f}, {d.pct_seed_high:+.1f}]",
        "mde_pct": d.pct_mde,
        "read_on": "run-clustered" if d.reading.value == "bootstrap" else "seed-level",
        "excludes_zero": d.excludes_zero,
        "runs": d.clusters,
        "seeds": d.seeds,
    }


def cmd_report(args: argparse.Namespace) -> None:
    out = args.out
    df = _load(out)
    cells = pd.read_csv(out / "cells.csv")
    per_seed = df.groupby(["method", "point", "seed"])[list(METRICS)].mean().reset_index()
    grid = per_seed.groupby(["method", "point"])[list(METRICS)].mean().reset_index()
    grid["seeds"] = per_seed.groupby(["method", "point"]).seed.nunique().to_numpy()
    grid["per_seed"] = (
        per_seed.groupby(["method", "point"])[METRIC]
        .apply(lambda s: " / ".join(f"{v:.2f}" for v in s))
        .to_numpy()
    )
    cost = cells.groupby(["method", "point"]).agg(
        batch_size=("batch_size", "first"),
        lr=("lr", "first"),
        steps=("steps", "first"),
        train_s=("train_seconds", "mean"),
    )
    grid = grid.join(cost, on=["method", "point"])
    grid.to_csv(out / "grid.csv", index=False, float_format="%.4f")
    best = grid.loc[grid.groupby("method")[METRIC].idxmin()].set_index("method")
    pairs = []
    for method in NAMES:
        ranked = grid[grid.method == method].sort_values(METRIC)
        if len(ranked) > 1:
            pairs.append(_paired(df, (method, ranked.point.iloc[1]), (method, ranked.point.iloc[0])))
    if set(NAMES) <= set(best.index):
        pairs.append(_paired(df, ("pctp", best.loc["pctp", "point"]), ("qcnet", best.loc["qcnet", "point"])))
    picks = {best.loc[m, "point"] for m in NAMES if m in best.index}
    both = set(grid[grid.method == "pctp"].point) & set(grid[grid.method == "qcnet"].point)
    for point in sorted(both):
        if picks != {point}:  # the pair at a shared pick is already there
            pairs.append(_paired(df, ("pctp", point), ("qcnet", point)))
    pairs = pd.DataFrame(pairs)
    pairs.to_csv(out / "pairs.csv", index=False, float_format="%.4f")
    notes = out / "reading.md"
    lines = [
        "# Training-settings grid: batch × learning rate per decoder (6 s, dev split)",
        "",
        "Built by `python eval/tuning.py report` from the committed `rows/` and `cells.csv` of this folder.",
        "",
        notes.read_text() if notes.is_file() else "",
        "## The grid",
        "",
        "Mean over seeds of the per-seed mean over the dev split's focal agents (m); `train s`: measured",
        "training seconds per cell (one thread, two cells side by side), val included.",
        "",
        "| decoder | point | batch | lr | steps | brier-minFDE₆ | per seed | minFDE₆ | minADE₆ | train s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in grid.sort_values(["method", METRIC]).itertuples():
        mark = " **(pick)**" if best.loc[r.method, "point"] == r.point else ""
        lines.append(
            f"| {NAMES[r.method]} | {r.point}{mark} | {r.batch_size} | {r.lr:g} | {r.steps} | "
            f"{r.brier_minFDE_6:.3f} | {r.per_seed} | {r.minFDE_6:.3f} | {r.minADE_6:.3f} | {r.train_s:.0f} |"
        )
    ran = set(grid.point)
    for point, _, spec, _ in _grid():
        if point not in ran:
            b, lr = spec.train["batch_size"], spec.train["lr"]
            lines.append(f"| both | {point} | {b} | {lr:g} | – | not run | | | | |")
    lines += [
        "",
        "## Paired differences on dev (brier-minFDE₆, a − b in % of b)",
        "",
        "Run-clustered: paired bootstrap over simulation runs × seeds (95 %). Seed-level: t-interval over",
        "the per-seed gaps (df = seeds − 1). MDE: minimum detectable effect at 80 % power. Read on the",
        "wider. The first rows: each decoder's runner-up against its pick. Then PCTP against QCNet-style",
        "at each one's pick, and at the other grid points: on the split the picks were made on, so these",
        "flatter both and are not test results.",
        "",
        "| a | b | gap | run-clustered | seed-level | MDE (%) | read on | runs | seeds |",
        "|---|---|---|---|---|---|---|---|---|",
        *[
            f"| {p.a} | {p.b} | {p.gap_pct:+.1f} % | {p.clustered} | {p.seed_level} | {p.mde_pct:.1f} | "
            f"{p.read_on} | {p.runs} | {p.seeds} |"
            for p in pairs.itertuples()
        ],
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    print(grid.to_string())
    print(pairs.to_string())
    print(f"report: {out / 'report.md'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cmd", choices=["rows", "report"])
    ap.add_argument("--out", type=Path, default=ROOT / "eval" / "reports" / "tuning")
    args = ap.parse_args()
    (cmd_rows if args.cmd == "rows" else cmd_report)(args)


if __name__ == "__main__":
    main()
