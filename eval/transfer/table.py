"""The cross-network check's table: every trained run scored on the test split of every test set, its
focal agents' K = 6 metrics, and paired differences between runs on the same agents with a bootstrap
interval clustered by simulation run (``pctp_sumo.metrics.paired``; one seed, so no seed interval).

    python eval/transfer/table.py --runs RUNS --data DATA [--only RUN]

``RUNS/<run>/`` are ``pctp-sumo train`` run folders (``syn``, ``city``, ``mix``; ``cv`` if present),
``DATA/<set>/`` the test sets (``synthetic``, ``cities``, ``heldout``). Each run's focal rows on each
set are kept as ``RUNS/<run>/transfer_<set>.parquet`` and reused; ``--only RUN`` scores just that run
(so runs can be scored side by side) and prints nothing. Prints Markdown.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from pctp_sumo.metrics.paired import paired_differences
from pctp_sumo.sweep.run import cell_rows
from pctp_sumo.training import predict

RUNS = {
    "syn": "synthetic default",
    "city": "cities",
    "mix": "mix (synthetic + Braunschweig, Berlin, Cologne)",
}
SETS = {
    "synthetic": "synthetic (6 networks)",
    "cities": "cities (6 real networks)",
    "heldout": "held-out Ingolstadt",
}
METRICS = ("brier_minFDE_6", "minADE_6", "MR_6")
#: (test set, a, b): the paired differences a − b reported under the table.
PAIRS = (
    ("cities", "city", "syn"),
    ("synthetic", "syn", "city"),
    ("heldout", "mix", "syn"),
    ("heldout", "city", "syn"),
    ("heldout", "mix", "city"),
)


def focal_rows(run: Path, data: Path) -> pd.DataFrame:
    kept = run / f"transfer_{data.name}.parquet"
    if kept.is_file():
        return pd.read_parquet(kept)
    scored = predict(run, split="test", data=data, device="cpu")  # focal agents only
    rows = cell_rows(scored, data, "test")
    rows = rows[rows["is_focal"]].assign(seed=0)
    rows.to_parquet(kept, index=False)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--only", default=None, help="score only this run")
    args = ap.parse_args()
    if args.only is not None:
        for s in SETS:
            focal_rows(args.runs / args.only, args.data / s)
        return
    runs = {k: v for k, v in {**RUNS, "cv": "constant velocity"}.items() if (args.runs / k).is_dir()}
    rows = {(r, s): focal_rows(args.runs / r, args.data / s) for r in runs for s in SETS}
    print("| trained on | " + " | ".join(SETS.values()) + " |")
    print("|---|" + "---|" * len(SETS))
    for r, name in runs.items():
        cells = []
        for s in SETS:
            m = rows[(r, s)][list(METRICS)].mean()
            cells.append(f"{m.brier_minFDE_6:.2f} / {m.minADE_6:.2f} / {m.MR_6:.2f}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    n = {s: (len(rows[(next(iter(runs)), s)]), rows[(next(iter(runs)), s)]["run_id"].nunique()) for s in SETS}
    print(
        "\nfocal agents (simulation runs) per test set: "
        + ", ".join(f"{s} {a} ({b})" for s, (a, b) in n.items())
    )
    print("\n| test set | a − b | brier-minFDE₆ a − b [95 % run-clustered CI] | relative |")
    print("|---|---|---|---|")
    for s, a, b in PAIRS:
        if (a, s) not in rows or (b, s) not in rows:
            continue
        d = paired_differences(rows[(a, s)], rows[(b, s)], ["brier_minFDE_6"])["brier_minFDE_6"]
        print(f"| {SETS[s]} | {a} − {b} | {d.diff:+.2f} m [{d.ci_low:+.2f}, {d.ci_high:+.2f}] "
              f"| {d.pct:+.1f} % [{d.pct_low:+.1f}, {d.pct_high:+.1f}] |")  # fmt: skip


if __name__ == "__main__":
    main()
