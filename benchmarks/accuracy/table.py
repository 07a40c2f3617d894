"""Last-epoch val brier-minFDE6 per variant and seed, mean and spread (max - min over seeds)."""

import csv
import sys
from pathlib import Path

out, variants = Path(sys.argv[1]), sys.argv[2:]
head = ["seed 1", "seed 2", "seed 3", "mean", "spread", "s/epoch"]
print(f"{'variant':10s} " + " ".join(f"{h:>7s}" for h in head))
for v in variants:
    vals, secs = [], []
    for seed in (1, 2, 3):
        rows = list(csv.DictReader((out / f"{v}-s{seed}" / "log.csv").open()))
        vals.append(float(rows[-1]["val_brier_minFDE_6"]))
        secs.append(sum(float(r["time_s"]) for r in rows) / len(rows))
    cells = " ".join(f"{x:7.3f}" for x in vals)
    print(f"{v:10s} {cells} {sum(vals) / 3:7.3f} {max(vals) - min(vals):7.3f} {sum(secs) / 3:7.1f}")
