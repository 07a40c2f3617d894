"""Runs trained outside the horizon study, paired with the study's cells on the same seeds and test
scenes: focal brier-minFDE6 and minFDE6 with bootstrap 95 % CIs over scenes and seeds, and the
min-over-modes error at 1 s.

    python eval/compare_with_study.py --runs 'RUNS/run{h}_s{s}' --against pctp qcnet \\
        [--horizons 30 60 90 120] [--seeds 0 1 2] [--data data/long12s]

``--runs`` is a folder pattern with ``{h}`` (horizon in steps) and ``{s}`` (seed): runs made with
``pctp-sumo train --data data/long12s --config eval/train/<cell settings>.toml --horizon H --seed S``
and scored with ``pctp-sumo eval --run RUN --split test --data data/long12s``. Each is compared with
the study's main-grid cells of the methods in ``--against`` (``pctp`` = the [1, 2, 6] PCTP cell) in
``--cells`` (default: the study's cache). A run's per-agent rows are computed once and kept as
``rows.parquet`` beside it (the sweep's ``cell_rows``).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import pandas as pd

from pctp_sumo.evaluation.sweep import cell_rows
from pctp_sumo.metrics.paired import paired_differences
from pctp_sumo.training import predict

CELLS = (
    Path(os.environ.get("PCTP_SUMO_CACHE", Path.home() / ".cache" / "pctp-sumo")) / "sweeps" / "horizon_sweep"
)
CELL_KEYS = {
    "pctp": "h{h:03d}-pctp-s1_2_6-seed{s}",
    "qcnet": "h{h:03d}-qcnet-seed{s}",
    "cv": "h{h:03d}-cv-seed{s}",
}
METRICS = ("brier_minFDE_6", "minFDE_6")


def run_rows(run: Path, data: Path) -> pd.DataFrame:
    path = run / "rows.parquet"
    if not path.is_file():
        cell_rows(predict(run, split="test", data=data, all_scored=True), data, "test").to_parquet(
            path, index=False
        )
    return pd.read_parquet(path)


def focal(frames: list[tuple[int, pd.DataFrame]]) -> pd.DataFrame:
    rows = pd.concat([f.assign(seed=s) for s, f in frames], ignore_index=True)
    return rows[rows["is_focal"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True, help="run folder pattern with {h} and {s}")
    ap.add_argument("--against", nargs="+", default=["pctp", "qcnet"], choices=sorted(CELL_KEYS))
    ap.add_argument("--horizons", nargs="+", type=int, default=[30, 60, 90, 120])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--data", type=Path, default=Path("data/long12s"))
    ap.add_argument("--cells", type=Path, default=CELLS)
    args = ap.parse_args()
    for h in args.horizons:
        seeds = [s for s in args.seeds if (Path(args.runs.format(h=h, s=s)) / "eval" / "test").is_dir()]
        if not seeds:
            continue
        mine = focal([(s, run_rows(Path(args.runs.format(h=h, s=s)), args.data)) for s in seeds])
        first_s = {
            "runs": [
                json.loads((Path(args.runs.format(h=h, s=s)) / "eval/test/metrics.json").read_text())[
                    "by_horizon_s"
                ]["1"]["minFDE_6"]
                for s in seeds
            ]
        }
        print(f"== horizon {h} steps, seeds {seeds}")
        for method in args.against:
            keys = [CELL_KEYS[method].format(h=h, s=s) for s in seeds]
            theirs = focal(
                [(s, pd.read_parquet(args.cells / k / "rows.parquet")) for s, k in zip(seeds, keys)]
            )
            first_s[method] = [
                json.loads((args.cells / k / "metrics.json").read_text())["by_cut"]["10"]["minFDE_6"]
                for k in keys
            ]
            for m in METRICS:
                r = paired_differences(mine, theirs, [m])[m]
                print(
                    f"  runs vs study {method:<6} {m:<15} {r.mean_a:7.3f} vs {r.mean_b:7.3f} m  "
                    f"{r.pct:+6.1f} % [{r.pct_low:+6.1f}, {r.pct_high:+6.1f}]"
                )
        for name, values in first_s.items():
            ratio = "".join(
                f"  runs / {n}: {sum(first_s['runs']) / sum(v):.2f}x"
                for n, v in first_s.items()
                if n != "runs"
            )
            print(
                f"  1 s min-over-modes, {name:<6} "
                + " / ".join(f"{v:.3f}" for v in values)
                + (ratio if name == "runs" else "")
            )


if __name__ == "__main__":
    main()
