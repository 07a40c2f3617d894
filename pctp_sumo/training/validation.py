"""The val split's AV2 metrics during training, and the run of a method with no weights (evaluated
once and checkpointed, not fitted)."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import torch

from pctp_sumo.constants import SELECTION_METRIC
from pctp_sumo.data.cache import SceneCache
from pctp_sumo.metrics import compute_metrics
from pctp_sumo.metrics.av2 import check_predictions
from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import commit_epoch
from pctp_sumo.training.config import RunConfig
from pctp_sumo.training.predict import collect_predictions
from pctp_sumo.training.runlog import close_logger

BEST_METRIC = SELECTION_METRIC  # lowest on val: best.pt


def val_metrics(model, val: SceneCache, horizon: int, run: RunConfig, device, out: Path) -> dict[str, float]:
    # Evaluation must not move the training RNG (its DataLoader draws a seed), or a resumed run would
    # continue from another random state than the uninterrupted one.
    with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
        preds = collect_predictions(model, val, horizon, batch_size=run.train.val_batch_size, device=device)
    # A diverged model (e.g. too high a learning rate) predicts NaN while its loss may still be finite.
    check_predictions(preds.loc, preds.prob, source=f"{out}: val predictions (training diverged?)")
    metrics = compute_metrics(preds.loc, preds.prob, preds.target, preds.target_valid, ks=(1, 6))
    return {f"val_{k}": float(v) for k, v in metrics.items()}


def evaluate_only(model, val_set, horizon, run, out, info, log, run_id: str) -> Path:
    def evaluate_and_save() -> None:
        row: dict[str, Any] = {"epoch": 0, "step": 0, "lr": 0.0}
        t0 = time.perf_counter()
        row.update(val_metrics(model, val_set, horizon, run, info.device, out))
        row["time_s"] = time.perf_counter() - t0
        state = {
            "model": model.state_dict(),
            "epoch": 0,
            "step": 0,
            "best": row.get(f"val_{BEST_METRIC}", math.nan),
            "rng": [torch.get_rng_state()],
            "log": [row],
            "run_id": run_id,
        }
        commit_epoch(out, state, True, [row])
        log.info(
            f"{run.model.method} has no weights: evaluated only; "
            + " ".join(f"{k}={v:.4g}" for k, v in row.items() if isinstance(v, float))
        )

    D.on_main(info, evaluate_and_save, "evaluating")
    close_logger(log)
    return out
