"""``pctp-sumo eval``: score a trained run on a split, write the tables and an AV2 submission.

Outputs (default folder ``RUN/eval/<split>/``; ``--out FILE`` puts the table at FILE and the rest beside
it with the same stem):
- ``metrics.csv`` (or ``.parquet``): the long table of ``horizons.breakdown_table``;
- ``metrics.json``: the same numbers nested (overall at the full horizon, by cut, by behaviour, by
  object type), plus the metric conventions and what was scored, and ``step_diagnostics`` (below);
- ``submission.parquet`` (``<stem>.submission.parquet`` with ``--out``): the focal predictions in
  the map frame, ``av2`` ``ChallengeSubmission`` format (not with ``--all-scored``: a single-agent
  submission holds one track per scenario).

**Step diagnostics** (``step_diagnostics``, also printed): at every 0.1 s step, the mean over the rows
valid there of the min-over-modes displacement error and of the error of the best mode (lowest
final-step error, the mode the AV2 metrics score), and at every whole second the mode spread: the
mean over rows of the K modes' mean distance to their centroid. A decoder whose modes collapse
(spread near 0) or whose first second is poorly anchored shows here, not in the horizon metrics.
Also per step, the best mode's step length (distance moved since the previous step, from the origin
at the last observed step) beside the truth's: a trajectory that jumps, e.g. where pivot-guided
segments meet, spikes there.

Metrics are computed in each agent's own frame (they are invariant to the rigid transform back to the
map frame). A split without ground truth (AV2-style test) gets the submission only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import EVAL_DIR, STEP_HZ
from pctp_sumo.data.manifest import read_manifest
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.submission import write_submission
from pctp_sumo.fileio import atomic_path, atomic_write, writable_file
from pctp_sumo.metrics import (
    DEFAULT_KS,
    MISS_THRESHOLD_M,
    MetricsRecord,
    score_predictions,
    terminal_summary,
)
from pctp_sumo.metrics.scoring import PredictionsLike, as_numpy
from pctp_sumo.overrides import Override

CONVENTIONS = (
    "AV2 leaderboard conventions: top-K modes by probability, renormalised; best mode = lowest final-step "
    "error among the top K; minADE is the ADE of that mode (minADE_any = min over modes); "
    f"MR = final error > {MISS_THRESHOLD_M} m; brier-minFDE = minFDE + (1 - p_best)^2. "
    "Horizon cuts re-select the best mode at each cut."
)
# Manifest column with the focal behaviour label (pctp_sumo.scenarios.manifest).
BEHAVIOUR_COLUMN = "focal_behaviour"
BATCH_KEY = "train.val_batch_size"  # eval --batch-size; without it predictions are batched by 32


@dataclass(frozen=True)
class EvalResult:
    table: pd.DataFrame
    metrics_path: Path | None
    json_path: Path
    submission_path: Path | None


def focal_behaviours(data_root: Path | None, scenario_ids: Sequence[str]) -> list[str] | None:
    """Each row's focal behaviour label from ``<data>/manifest.parquet``; None without a manifest
    (real AV2 data) or without a behaviour column."""
    if data_root is None:
        return None
    manifest = read_manifest(data_root, ["scenario_id", BEHAVIOUR_COLUMN])
    if manifest is None or BEHAVIOUR_COLUMN not in manifest.columns or "scenario_id" not in manifest.columns:
        return None
    labels = dict(zip(manifest["scenario_id"].astype(str), manifest[BEHAVIOUR_COLUMN].astype(str)))
    return [labels.get(str(s), "unknown") for s in scenario_ids]


def json_ready(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, float | np.floating):
        return None if math.isnan(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def check_metrics_path(path: str | Path) -> Path:
    """A metrics file path that can be written: .csv or .parquet, not a folder, in a writable folder."""
    path = Path(path)
    if path.is_dir():
        raise PctpError(f"--out {path} is a folder; give a metrics file path ending in .csv or .parquet")
    if path.suffix not in (".csv", ".parquet"):
        raise PctpError(f"{path}: metrics file must end in .csv or .parquet")
    return writable_file(path, "metrics file")


def write_table(df: pd.DataFrame, path: Path) -> Path:
    """CSV or Parquet by suffix, atomically."""
    with atomic_path(path) as tmp:
        if path.suffix == ".csv":
            df.to_csv(tmp, index=False, float_format="%.6f")
        else:
            df.to_parquet(tmp, index=False)
    return path


def evaluate_predictions(
    preds: PredictionsLike,
    metrics_path: Path,
    submission_path: Path | None,
    behaviours: Sequence[str] | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    meta: dict[str, Any] | None = None,
) -> EvalResult:
    """Score ``preds``; write the table to ``metrics_path`` (.csv/.parquet), the JSON beside it and,
    unless ``submission_path`` is None, the submission."""
    metrics_path = check_metrics_path(metrics_path)
    loc, prob = as_numpy(preds.loc), as_numpy(preds.prob)
    valid = as_numpy(preds.target_valid, bool)
    sub_path = None
    if submission_path is not None:
        from pctp_sumo.data.features import to_map_frame

        loc_map = to_map_frame(loc, as_numpy(preds.origin)[:, None], as_numpy(preds.theta)[:, None])
        sub_path = write_submission(
            submission_path,
            [str(s) for s in preds.scenario_ids],
            [str(t) for t in preds.track_ids],
            loc_map,
            prob,
        )
    info = {**(meta or {}), "rows": len(prob), "modes": int(loc.shape[1]), "horizon_steps": int(loc.shape[2])}
    json_path = metrics_path.with_suffix(".json")
    json_path.parent.mkdir(parents=True, exist_ok=True)
    if not valid.any():  # a test split without futures: only the submission makes sense
        atomic_write(json_path, json.dumps({**info, "ground_truth": False}, indent=2))
        return EvalResult(pd.DataFrame(), None, json_path, sub_path)
    table = score_predictions(preds, behaviours, ks)
    write_table(table, metrics_path)
    record = MetricsRecord.from_table(table, rows=len(prob))
    payload = {**info, "ground_truth": True, "conventions": CONVENTIONS, **record.to_json()}
    payload["step_diagnostics"] = step_diagnostics(loc, as_numpy(preds.target), valid)
    atomic_write(json_path, json.dumps(json_ready(payload), indent=2))
    return EvalResult(table, metrics_path, json_path, sub_path)


def step_diagnostics(loc: np.ndarray, target: np.ndarray, valid: np.ndarray) -> dict[str, Any]:
    """Per-step errors and per-second mode spread (see the module docstring); loc (S, K, F, 2),
    target (S, F, 2), valid (S, F). Steps without any valid row give NaN (None in JSON)."""
    dist = np.linalg.norm(loc - target[:, None], axis=-1)  # (S, K, F)
    last = valid.shape[1] - 1 - np.argmax(valid[:, ::-1], axis=1)  # each row's last valid step
    rows = np.arange(len(dist))
    best = np.argmin(dist[rows, :, last], axis=1)  # (S,) lowest final-step error
    count = valid.sum(0)

    def mean_over_rows(x: np.ndarray, mask: np.ndarray = valid) -> list[float]:  # (S, F) → (F,)
        n = mask.sum(0)
        with np.errstate(invalid="ignore"):
            return (np.where(mask, x, 0.0).sum(0) / np.where(n > 0, n, np.nan)).tolist()

    # step lengths from the origin (the agent-frame position at the last observed step) on
    best_path = loc[rows, best]
    origin = np.zeros_like(best_path[:, :1])
    pred_step = np.linalg.norm(np.diff(np.concatenate([origin, best_path], 1), axis=1), axis=-1)
    true_step = np.linalg.norm(np.diff(np.concatenate([origin, target], 1), axis=1), axis=-1)
    both = valid & np.concatenate([np.ones_like(valid[:, :1]), valid[:, :-1]], axis=1)

    spread = np.linalg.norm(loc - loc.mean(1, keepdims=True), axis=-1).mean(1)  # (S, F)
    spread_all = np.nanmean(np.where(valid.any(1, keepdims=True), spread, np.nan), axis=0)
    seconds = range(STEP_HZ, loc.shape[2] + 1, STEP_HZ)
    return {
        "t_s": [round((i + 1) / STEP_HZ, 1) for i in range(loc.shape[2])],
        "min_over_modes_m": mean_over_rows(dist.min(1)),
        "best_mode_m": mean_over_rows(dist[rows, best]),
        "rows": count.tolist(),
        "mode_spread_m": {f"{s // STEP_HZ}": float(spread_all[s - 1]) for s in seconds},
        "best_mode_step_m": mean_over_rows(pred_step, both),
        "true_step_m": mean_over_rows(true_step, both),
    }


def format_step_diagnostics(diag: dict[str, Any]) -> str:
    """Two per-step tables (one row per second, one column per 0.1 s) and the spread per second."""
    steps = len(diag["t_s"])
    tables = (
        ("min_over_modes_m", "min-over-modes error (m)"),
        ("best_mode_m", "best-mode error (m)"),
        ("best_mode_step_m", "best-mode step length (m per 0.1 s; a spike is a jump in the trajectory)"),
    )
    header = "  s   " + " ".join(f"{'+' + format((j + 1) / STEP_HZ, '.1f'):>6s}" for j in range(STEP_HZ))
    lines = []
    for key, title in tables:
        lines += [f"{title} at each 0.1 s step (row: whole seconds before the step)", header]
        for s0 in range(0, steps, STEP_HZ):
            vals = [math.nan if v is None else v for v in diag[key][s0 : s0 + STEP_HZ]]
            lines.append(f"{s0 // STEP_HZ:3d}   " + " ".join(f"{v:6.2f}" for v in vals))
    jump = _largest_jump(diag)
    if jump:
        lines.append(jump)
    lines.append(
        "mode spread (m, mean distance of the modes to their centroid): "
        + ", ".join(f"{s} s {math.nan if v is None else v:.2f}" for s, v in diag["mode_spread_m"].items())
    )
    return "\n".join(lines)


def _largest_jump(diag: dict[str, Any]) -> str:
    """The step where the best mode moves furthest beyond the truth, in one line ('' if none)."""
    pred = np.array([np.nan if v is None else v for v in diag.get("best_mode_step_m", [])], float)
    true = np.array([np.nan if v is None else v for v in diag.get("true_step_m", [])], float)
    if not np.isfinite(pred - true).any():
        return ""
    i = int(np.nanargmax(pred - true))
    return (
        f"largest best-mode step beyond the truth: {pred[i]:.2f} m at {diag['t_s'][i]:.1f} s "
        f"(truth {true[i]:.2f} m; median best-mode step {np.nanmedian(pred):.2f} m)"
    )


def evaluate_run(
    run_dir: str | Path,
    split: str = "val",
    out: str | Path | None = None,
    data: str | Path | None = None,
    all_scored: bool = False,
    quiet: bool = False,
    device: str = "auto",
    overrides: Sequence[Override] = (),
) -> EvalResult:
    """Evaluate ``run_dir``'s best checkpoint on ``split`` on ``device`` (cpu, cuda[:N], or auto: cuda
    where available); print the table unless ``quiet``. ``overrides`` (``eval --set``) may set the
    prediction batch size and threads only."""
    from pctp_sumo.training.config import eval_settings
    from pctp_sumo.training.runinfo import checkpoint_path, read_run_info  # imports torch

    run_dir = Path(run_dir)
    checkpoint_path(run_dir, "best")
    info = read_run_info(run_dir)
    settings = eval_settings(info.run, overrides)
    if out is None:
        metrics_path = run_dir / EVAL_DIR / split / "metrics.csv"
        sub_path = metrics_path.with_name("submission.parquet")
    else:
        metrics_path = Path(out)
        sub_path = metrics_path.with_name(f"{metrics_path.stem}.submission.parquet")
    check_metrics_path(metrics_path)
    from pctp_sumo.training import predict

    data_root = Path(data) if data is not None else info.data
    if settings.threads:
        import torch

        torch.set_num_threads(settings.threads)
    batch = {"batch_size": settings.val_batch_size} if any(o.key == BATCH_KEY for o in overrides) else {}
    preds = predict(run_dir, split=split, data=data_root, all_scored=all_scored, device=device, **batch)
    meta = {"run": str(run_dir), "split": split, "all_scored": all_scored}
    if data_root is not None:
        meta["data"] = str(data_root)
    result = evaluate_predictions(
        preds,
        metrics_path,
        None if all_scored else sub_path,
        behaviours=focal_behaviours(data_root, preds.scenario_ids),
        meta=meta,
    )
    if not quiet:
        who = "all scored agents" if all_scored else "focal agents"
        print(f"{run_dir} on {split}: {len(preds.scenario_ids)} {who}")
        if result.table.empty:
            print(f"{split} has no ground-truth futures: metrics skipped")
        else:
            print(terminal_summary(result.table))
            diag = json.loads(result.json_path.read_text())["step_diagnostics"]
            print(format_step_diagnostics(diag))
        for p in (result.metrics_path, result.json_path, result.submission_path):
            if p is not None:
                print(f"wrote {p}")
    return result
