"""Runs trained outside the horizon study, paired with the study's cells on the same seeds and test
scenes: focal brier-minFDE6 and minFDE6 with bootstrap 95 % CIs over scenes and seeds, and the
min-over-modes error at 1 s.

    python eval/compare_with_study.py --runs 'RUNS/run{h}_s{s}' --against pctp qcnet \\
        [--vs NAME='OTHER/run{h}_s{s}' ...] [--horizons 30 60 90 120] [--seeds 0 1 2] [--data data/long12s]

``--runs`` is a folder pattern with ``{h}`` (horizon in steps) and ``{s}`` (seed): runs made with
``pctp-sumo train --data data/long12s --config eval/train/<cell settings>.toml --horizon-steps H --seed S``
and scored with ``pctp-sumo eval --run RUN --split test --data data/long12s``. Each is compared with
the cells of the methods in ``--against`` in the study's main grid (``--spec``'s "methods" family,
in its own runs folder), and with each ``--vs`` set of runs made the same way (e.g. the baseline
trained with the same loss change). A run's per-agent rows are computed once and kept as ``rows.parquet``
beside it (the sweep's ``cell_rows``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from pctp_sumo.constants import EVAL_DIR, METRICS_FILE
from pctp_sumo.fileio import atomic_path
from pctp_sumo.metrics.paired import paired_differences
from pctp_sumo.metrics.record import MetricsRecord
from pctp_sumo.sweep.result import read_cell_result
from pctp_sumo.sweep.run import cell_rows, default_runs
from pctp_sumo.sweep.spec import load_spec, plan
from pctp_sumo.training import predict

METRICS = ("brier_minFDE_6", "minFDE_6")


def run_rows(run: Path, data: Path) -> pd.DataFrame:
    path = run / "rows.parquet"
    if not path.is_file():
        rows = cell_rows(predict(run, split="test", data=data, all_scored=True), data, "test")
        with atomic_path(path) as tmp:
            rows.to_parquet(tmp, index=False)
    return pd.read_parquet(path)


def focal(frames: list[tuple[int, pd.DataFrame]]) -> pd.DataFrame:
    rows = pd.concat([f.assign(seed=s) for s, f in frames], ignore_index=True)
    return rows[rows["is_focal"]]


def eval_metrics(run: Path) -> MetricsRecord:
    """The scores ``pctp-sumo eval --split test`` wrote for ``run``."""
    path = run / EVAL_DIR / "test" / METRICS_FILE
    return MetricsRecord.from_json(json.loads(path.read_text()), str(path))


def scored_runs(runs: dict[int, Path], data: Path) -> tuple[pd.DataFrame, list[float]]:
    """Seed → scored run folder: the focal rows of all seeds, and each run's min-over-modes error at
    1 s (from its ``pctp-sumo eval`` metrics)."""
    first_s = [eval_metrics(r).at_seconds(1)["minFDE_6"] for r in runs.values()]
    return focal([(s, run_rows(r, data)) for s, r in runs.items()]), first_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="run folder pattern with {h} and {s}")
    ap.add_argument("--against", nargs="+", default=["pctp", "qcnet"])
    ap.add_argument(
        "--vs", action="append", default=[], metavar="NAME=PATTERN", help="another run set to pair with"
    )
    ap.add_argument("--horizons", nargs="+", type=int, default=[30, 60, 90, 120])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--data", type=Path, default=Path("data/long12s"))
    ap.add_argument("--spec", type=Path, default=Path("eval/horizon_sweep.toml"))
    args = ap.parse_args()
    spec = load_spec(args.spec)
    cells_dir = default_runs(spec, args.spec)
    main_grid = {
        (i.cell.method, i.cell.horizon, i.cell.seed): i.cell.key for i in plan(spec) if i.family == "methods"
    }
    missing = sorted({m for m in args.against} - {m for m, _, _ in main_grid})
    if missing:
        raise SystemExit(
            f"{args.spec}: no main-grid cells of {', '.join(missing)}; its methods: {', '.join(spec.methods)}"
        )
    bad = [item for item in args.vs if "=" not in item or "{h}" not in item or "{s}" not in item]
    if bad:
        raise SystemExit(f"--vs {bad[0]!r}: expected NAME=PATTERN, the pattern with {{h}} and {{s}}")
    others = dict(item.split("=", 1) for item in args.vs)
    for h in args.horizons:
        runs = {s: Path(args.runs.format(h=h, s=s)) for s in args.seeds}
        runs = {s: r for s, r in runs.items() if (r / "eval" / "test" / "metrics.json").is_file()}
        if not runs:
            continue
        mine, first_s = scored_runs(runs, args.data)
        first_s = {"runs": first_s}
        print(f"== horizon {h} steps, seeds {list(runs)}")
        rivals = {}
        for method in args.against:
            cells = [cells_dir / main_grid[(method, h, s)] for s in runs]
            frames = [(s, pd.read_parquet(c / "rows.parquet")) for s, c in zip(runs, cells)]
            rivals[f"study {method}"] = focal(frames)
            first_s[method] = [
                read_cell_result(c / METRICS_FILE).metrics.at_seconds(1)["minFDE_6"] for c in cells
            ]
        for name, pattern in others.items():
            theirs = {s: Path(pattern.format(h=h, s=s)) for s in runs}
            unscored = [r for r in theirs.values() if not (r / "eval/test/metrics.json").is_file()]
            if unscored:
                raise SystemExit(f"--vs {name}: {unscored[0]} has no eval/test/metrics.json (not scored)")
            rivals[name], first_s[name] = scored_runs(theirs, args.data)
        for rival, theirs in rivals.items():
            for m in METRICS:
                r = paired_differences(mine, theirs, [m])[m]
                print(
                    f"  runs vs {rival:<14} {m:<15} {r.mean_a:7.3f} vs {r.mean_b:7.3f} m  "
                    f"{r.pct:+6.1f} % [{r.pct_low:+6.1f}, {r.pct_high:+6.1f}]"
                )
        for name, values in first_s.items():
            ratio = "" if name == "runs" else f"  (runs / {name}: {sum(first_s['runs']) / sum(values):.2f}x)"
            print(f"  1 s min-over-modes, {name:<6} " + " / ".join(f"{v:.3f}" for v in values) + ratio)


if __name__ == "__main__":
    main()
