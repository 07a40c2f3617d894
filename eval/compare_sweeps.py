"""Two sweeps' main grids paired on the same seeds and test scenes, e.g. one training budget against
another: for every horizon both have, each method of sweep A against the same method of sweep B and
against every other method of A and of B, as focal brier-minFDE6 and minFDE6 differences with
bootstrap 95 % CIs over scenes and seeds, and the min-over-modes error at 1 s.

    PCTP_SUMO_CACHE=STUDY_CACHE python eval/compare_sweeps.py eval/budget_3x.toml eval/budget_1x.toml

Both sweeps must have scored their cells (``pctp-sumo sweep SPEC`` writes each cell's
``rows.parquet`` and ``metrics.json``); an unscored cell is left out, with a line saying so. Pairing
keeps the seeds and agents both sides scored (``pair_rows``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from pctp_sumo.constants import METRICS_FILE, STEP_HZ
from pctp_sumo.metrics.paired import paired_differences
from pctp_sumo.sweep.paired_report import load_rows
from pctp_sumo.sweep.report import first_second, results_frame
from pctp_sumo.sweep.result import read_cell_result
from pctp_sumo.sweep.run import default_runs
from pctp_sumo.sweep.spec import load_spec, plan

METRICS = ("brier_minFDE_6", "minFDE_6")
Key = tuple[str, float]  # (method, horizon in s)


def main_grid(spec_path: Path) -> tuple[dict[Key, pd.DataFrame], dict[Key, float]]:
    """A sweep's "methods" family, keyed by (method, horizon in s): every scored seed's focal rows,
    and the report's own first-second figure (the mean over those seeds of the min-over-modes error
    at the 1 s cut, as in ``first_second.csv``)."""
    spec = load_spec(spec_path)
    runs = default_runs(spec, spec_path)
    items = [i for i in plan(spec) if i.family == "methods" and i.cell.method != "cv"]
    rows = {(label, h): df[df["is_focal"]] for (_, label, h), df in load_rows(items, runs).items()}
    results = {}
    for item in items:
        metrics = runs / item.cell.key / METRICS_FILE
        if metrics.is_file():
            results[item.cell.key] = read_cell_result(metrics)
        else:
            print(f"{spec_path.stem}: {item.cell.key} is not scored yet; left out")
    first = first_second(results_frame(items, results))
    return rows, {(r.label, r.horizon_s): r.minFDE_6_mean for r in first.itertuples()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec_a", type=Path)
    ap.add_argument("spec_b", type=Path)
    args = ap.parse_args()
    a_name, b_name = args.spec_a.stem, args.spec_b.stem
    if a_name == b_name:
        raise SystemExit(f"{args.spec_a} and {args.spec_b}: give the two sweeps' specs different names")
    grids = {a_name: main_grid(args.spec_a), b_name: main_grid(args.spec_b)}
    horizons = sorted({h for _, h in grids[a_name][0]} & {h for _, h in grids[b_name][0]})
    for h in horizons:
        # (label, sweep, focal rows, 1 s error) of every method both sweeps ran at this horizon
        sides = [
            (f"{name} {m}", name, rows[(m, h)], first[(m, h)])
            for name, (rows, first) in grids.items()
            for m, hh in sorted(rows)
            if hh == h
        ]
        seeds = sorted(set.intersection(*(set(side[2]["seed"]) for side in sides)))
        print(f"== horizon {round(h * STEP_HZ)} steps, seeds {seeds}")
        for i, (x, sweep, x_rows, _) in enumerate(sides):
            if sweep != a_name:
                continue
            for y, _, y_rows, _ in sides[i + 1 :]:
                for m, r in paired_differences(x_rows, y_rows, METRICS).items():
                    print(
                        f"  {x:>16} vs {y:<16} {m:<15} {r.mean_a:7.3f} vs {r.mean_b:7.3f} m  "
                        f"{r.pct:+6.1f} % [{r.pct_low:+6.1f}, {r.pct_high:+6.1f}]"
                    )
        for name, _, _, err in sides:
            print(f"  1 s min-over-modes error, {name:<16} {err:.3f} m")


if __name__ == "__main__":
    main()
