"""The measured cost of one optimizer step of a config on a dataset: a few real steps (batch loading,
forward, loss, backward, AdamW) timed after one warm-up step, for estimates such as a sweep's
``--dry-run``. Validation and the feature cache's first build are not part of it."""

from __future__ import annotations

import functools
import itertools
import os
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import open_split
from pctp_sumo.training.config import RunConfig, resolve_config
from pctp_sumo.training.precision import autocast, to_float32


def measure_step_seconds(
    data: str | Path, config: str | Path | RunConfig | dict[str, Any], horizon: int, steps: int = 3
) -> float:
    """Median seconds of ``steps`` optimizer steps (after one warm-up step) of ``config`` at
    ``horizon`` on ``data``'s train split, on the CPU with the config's thread count."""
    from pctp_sumo.model import build_model

    run = resolve_config(config, horizon=horizon)
    t = run.train
    torch.set_num_threads(t.threads or max(1, os.cpu_count() or 1))
    scenes = open_split(data, "train", t.num_history, workers=t.cache_workers or None)
    torch.manual_seed(t.seed)
    model = build_model(run.model, num_history=t.num_history, horizon=horizon)
    if not (bool(getattr(model, "trainable", True)) and any(True for _ in model.parameters())):
        return 0.0
    loader = DataLoader(
        scenes,
        batch_size=t.batch_size,
        shuffle=False,
        collate_fn=functools.partial(Batch.collate, horizon=horizon),
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=t.lr)
    device = torch.device("cpu")
    batches = itertools.chain.from_iterable(itertools.repeat(loader))
    times = []
    model.train()
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        batch = next(batches)
        with autocast(device, t.precision):
            pred = model(batch)
        loss, _ = model.loss(batch, to_float32(pred))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])
