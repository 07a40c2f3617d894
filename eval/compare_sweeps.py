"""Two sweeps' main grids paired on the same seeds and test scenes, e.g. one training budget against
another: for every horizon both have, each method of sweep A against the same method of sweep B and
against every other method of A and of B, as focal brier-minFDE6 and minFDE6 differences with
bootstrap 95 % CIs over scenes and seeds, and the min-over-modes error at 1 s.

    PCTP_SUMO_CACHE=/work/cache python eval/compare_sweeps.py eval/budget_3x.toml eval/budget_1x.toml

Both sweeps must have scored their cells (``pctp-sumo sweep SPEC`` writes each cell's
``rows.parquet`` and ``metrics.json``); a cell either lacks is left out, with a line saying so.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from pctp_sumo.evaluation.spec import load_spec, plan
from pctp_sumo.evaluation.sweep import default_runs
from pctp_sumo.metrics.paired import paired_differences

METRICS = ("brier_minFDE_6", "minFDE_6")


def main_grid(spec_path: Path) -> dict[tuple[str, int], dict[int, Path]]:
    """(method, horizon in steps) → seed → scored cell folder, for a sweep's "methods" family."""
    spec = load_spec(spec_path)
    cells = default_runs(spec, spec_path)
    out: dict[tuple[str, int], dict[int, Path]] = {}
    for item in plan(spec):
        if item.family != "methods":
            continue
        folder = cells / item.cell.key
        if not ((folder / "rows.parquet").is_file() and (folder / "metrics.json").is_file()):
            print(f"{spec_path.stem}: {item.cell.key} is not scored yet; left out")
            continue
        out.setdefault((item.cell.method, item.cell.horizon), {})[item.cell.seed] = folder
    return out


def focal_rows(cells: dict[int, Path], seeds: list[int]) -> pd.DataFrame:
    frames = [pd.read_parquet(cells[s] / "rows.parquet").assign(seed=s) for s in seeds]
    rows = pd.concat(frames, ignore_index=True)
    return rows[rows["is_focal"]]


def first_second(cells: dict[int, Path], seeds: list[int]) -> float:
    """Mean over seeds of the min-over-modes final error at the 1 s cut."""
    values = [json.loads((cells[s] / "metrics.json").read_text())["by_cut"]["10"]["minFDE_6"] for s in seeds]
    return sum(values) / len(values)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec_a", type=Path)
    ap.add_argument("spec_b", type=Path)
    args = ap.parse_args()
    grids = {args.spec_a.stem: main_grid(args.spec_a), args.spec_b.stem: main_grid(args.spec_b)}
    a_name, b_name = args.spec_a.stem, args.spec_b.stem
    horizons = sorted({h for _, h in grids[a_name]} & {h for _, h in grids[b_name]})
    for h in horizons:
        sides = {
            f"{name} {method}": cells
            for name, grid in grids.items()
            for (method, hh), cells in sorted(grid.items())
            if hh == h and method != "cv"
        }
        seeds = sorted(set.intersection(*(set(c) for c in sides.values())))
        print(f"== horizon {h} steps, seeds {seeds}")
        rows = {name: focal_rows(cells, seeds) for name, cells in sides.items()}
        names = list(sides)
        for i, x in enumerate(names):
            if not x.startswith(a_name):
                continue
            for y in names[i + 1 :]:
                for m in METRICS:
                    r = paired_differences(rows[x], rows[y], [m])[m]
                    print(
                        f"  {x:>16} vs {y:<16} {m:<15} {r.mean_a:7.3f} vs {r.mean_b:7.3f} m  "
                        f"{r.pct:+6.1f} % [{r.pct_low:+6.1f}, {r.pct_high:+6.1f}]"
                    )
        for name, cells in sides.items():
            print(f"  1 s min-over-modes error, {name:<16} {first_second(cells, seeds):.3f} m")


if __name__ == "__main__":
    main()
