"""The one line ``pctp-sumo train`` ends with: the best val metric, the step it came at, the
checkpoint that holds it and the command's wall time (also for a method with no weights)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Final

from pctp_sumo.constants import BEST_CHECKPOINT, CHECKPOINT_DIR, RUN_LOG_FILE
from pctp_sumo.training.checkpoint import read_log_csv

SUMMARY_METRIC: Final = "val_brier_minFDE_6"  # the metric best.pt is chosen by


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def run_summary(run_dir: str | Path, wall_seconds: float) -> str:
    """``train: best val brier_minFDE_6 2.345 at step 120 (epoch 4 of 4) -> RUN/checkpoints/best.pt;
    wall 12.3 s`` for the run in ``run_dir``; without a finite val metric it says so."""
    run_dir = Path(run_dir)
    rows = read_log_csv(run_dir / RUN_LOG_FILE)
    best_path = run_dir / CHECKPOINT_DIR / BEST_CHECKPOINT
    wall = f"wall {wall_seconds:.1f} s"
    scored = [(r, _number(r.get(SUMMARY_METRIC))) for r in rows]
    scored = [(r, v) for r, v in scored if math.isfinite(v)]
    if not scored:
        steps = rows[-1].get("step", "0") if rows else "0"
        return f"train: no finite val metric after {steps} steps -> {best_path}; {wall}"
    row, value = min(scored, key=lambda rv: rv[1])
    name = SUMMARY_METRIC.removeprefix("val_")
    step = int(_number(row.get("step")))
    where = f"at step {step} (epoch {row.get('epoch')} of {rows[-1].get('epoch')})"
    if step == 0 and len(rows) == 1:
        where = "(no weights: evaluated only)"
    return f"train: best val {name} {value:.4g} {where} -> {best_path}; {wall}"
