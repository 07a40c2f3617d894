"""Training speed per preset: samples (scenes) per second of full optimizer steps on CPU, parameter
counts of PCTP and the QCNet-style baseline at the same preset, and PCTP's step time relative to it.

    python benchmarks/bench_train.py --data DIR [--presets tiny small paper] [--steps 10] [--threads 2]

Aims: PCTP adds < 27 % parameters over the baseline (the reference code adds ~27 %) and
takes <= 1.3x its step time (compared in CPU time: on a shared machine wall time mostly measures the
other jobs; one thread by default for the same reason). Batches are the preset's batch size
(``--batch`` overrides), shuffled from the train split's feature cache; the first ``--warmup`` steps
are not timed.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import open_split
from pctp_sumo.model import build_model
from pctp_sumo.training.config import preset
from pctp_sumo.training.loop import param_groups


def time_steps(model, batches, lr: float, warmup: int) -> tuple[float, float]:
    """(wall, CPU) seconds per optimizer step, averaged over the timed batches."""
    opt = torch.optim.AdamW(param_groups(model, 1e-4), lr=lr)
    model.train()
    wall = cpu = 0.0
    for i, batch in enumerate(batches):
        t0, c0 = time.perf_counter(), time.process_time()
        loss, _ = model.loss(batch, model(batch))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= warmup:
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
    n = max(1, len(batches) - warmup)
    return wall / n, cpu / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument("--methods", nargs="+", default=["pctp", "qcnet"])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--params-only", action="store_true", help="count parameters, time nothing")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    tmp = None
    if args.data is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from av2_fixtures import write_dataset

        tmp = tempfile.TemporaryDirectory()
        args.data = write_dataset(Path(tmp.name), {"train": 64})
        print("no --data: timing the hand-made test scenarios")
    scenes = open_split(args.data, "train")
    print(f"{len(scenes)} train scenes from {args.data}; horizon {args.horizon}; {args.threads} threads")
    print(
        f"{'preset':7s} {'method':7s} {'params':>10s} {'batch':>5s} {'wall s/step':>11s} {'CPU s/step':>10s} "
        f"{'samples/s':>9s} {'per CPU-s':>9s}"
    )
    for name in args.presets:
        run = preset(name)
        batch_size = args.batch or run.train.batch_size
        loader = DataLoader(
            scenes,
            batch_size=batch_size,
            shuffle=True,
            generator=torch.Generator().manual_seed(0),
            collate_fn=functools.partial(Batch.collate, horizon=args.horizon),
        )
        batches = []
        while not args.params_only and len(batches) < args.steps + args.warmup:
            batches += list(loader)
        batches = batches[: args.steps + args.warmup]
        results = {}
        for method in args.methods:
            torch.manual_seed(0)
            cfg = dataclasses.replace(run.model, method=method)
            model = build_model(cfg, num_history=scenes.num_history, horizon=args.horizon)
            n = sum(p.numel() for p in model.parameters())
            if n == 0:
                print(f"{name:7s} {method:7s} {n:10d}  (no weights: not trained)")
                continue
            if args.params_only:
                results[method] = (n, math.nan)
                print(f"{name:7s} {method:7s} {n:10d}")
                continue
            dt, cpu = time_steps(model, batches, run.train.lr, args.warmup)
            results[method] = (n, cpu)
            print(
                f"{name:7s} {method:7s} {n:10d} {batch_size:5d} {dt:11.3f} {cpu:10.3f} "
                f"{batch_size / dt:9.1f} {batch_size / cpu:9.1f}"
            )
        if "pctp" in results and "qcnet" in results:
            (np_, tp), (nq, tq) = results["pctp"], results["qcnet"]
            timing = "" if args.params_only else f", step time {tp / tq:.2f}x (aim <= 1.3x)"
            print(
                f"{name:7s} pctp/qcnet: parameters {np_ / nq:.3f}x (+{(np_ / nq - 1) * 100:.1f} %; reference "
                f"+27 %){timing}"
            )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
