"""Model benchmark: parameters per method and preset, training samples/s, PCTP/QCNet step-time ratio.

Synthetic AV2-like batches (``tests/model_fixtures.py``): 30–60 agents spread over 200 m × 200 m,
100–200 lane polygons with 7 points each over 300 m × 300 m, 50 history and 60 future steps.
A training step is forward + loss + backward + AdamW.

    python benchmarks/bench_model.py --presets small paper --batch 8 --steps 5
    python benchmarks/bench_model.py --presets small --batch 16 --data /path/to/generated/dataset

Reference points: reference QCNet at AV2 size trains at 0.37 scenarios/s on this 2-core
CPU; targets are paper ≥ 0.74/s, small ≥ 50/s, PCTP step ≤ 1.3× QCNet-style, PCTP params < +27 %.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from model_fixtures import synthetic_scene  # noqa: E402

from pctp_sumo.data.batch import Batch  # noqa: E402
from pctp_sumo.model import PRESETS, build_model  # noqa: E402

METHODS = ("pctp", "qcnet", "endpoint", "mlp")
QCNET_REFERENCE_PARAMS = 7_660_673


def make_batches(num: int, batch: int, seed: int = 0) -> list[Batch]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(num):
        scenes = [
            synthetic_scene(
                seed * 1000 + i * batch + j,
                num_agents=int(rng.integers(30, 61)),
                num_polygons=int(rng.integers(100, 201)),
                points_per_polygon=7,
                agent_extent=100.0,
                map_extent=150.0,
            )
            for j in range(batch)
        ]
        out.append(Batch.collate(scenes, horizon=60))
    return out


def real_batches(data: Path, num: int, batch: int) -> list[Batch]:
    """Batches of scenes read from a dataset folder in the AV2 layout (its train split)."""
    from pctp_sumo.data.cache import _build_one
    from pctp_sumo.data.reader import list_scenarios

    files = list_scenarios(data, "train")[: num * batch]
    scenes = [_build_one(f, 50) for f in files]
    return [
        Batch.collate(scenes[i * batch : (i + 1) * batch], horizon=60) for i in range(len(scenes) // batch)
    ]


def time_train_steps(model, batches: list[Batch], warmup: int = 1) -> tuple[float, float]:
    """Wall and process-CPU seconds per training step (medians over the timed steps). On a shared
    machine the CPU time is the steadier figure: other processes inflate wall time, not CPU time."""
    opt = torch.optim.AdamW(model.parameters(), lr=5e-4)
    model.train()
    times, cpu = [], []
    for i, b in enumerate(batches):
        t0, c0 = time.perf_counter(), time.process_time()
        pred = model(b)
        loss, _ = model.loss(b, pred)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return float(np.median(times)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--batch", type=int, default=8, help="scenes per step")
    ap.add_argument("--steps", type=int, default=4, help="timed steps (plus one warm-up)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: CPU time = compute time)")
    ap.add_argument("--data", type=Path, help="time on this dataset's train scenes instead of synthetic ones")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    source = args.data or "synthetic AV2-like scenes"
    print(f"threads={args.threads} batch={args.batch} scenes, {args.steps} timed steps, {source}")
    print(f"load average at start: {os.getloadavg()[0]:.2f} (timings are only comparable at low load)\n")
    print(
        f"{'preset':8s} {'method':9s} {'params':>10s} {'vs qcnet':>9s} {'s/step':>8s} {'scenes/s':>9s} "
        f"{'cpu s/step':>10s} {'scenes/cpu-s':>12s}"
    )
    for preset in args.presets:
        batch = args.batch
        if args.data:
            batches = real_batches(args.data, args.steps + 1, batch)
        else:
            batches = make_batches(args.steps + 1, batch)
        step_time: dict[str, float] = {}
        cpu_time: dict[str, float] = {}
        params: dict[str, int] = {}
        for method in args.methods:
            model = build_model(dataclasses.replace(PRESETS[preset], method=method), 50, 60)
            params[method] = sum(p.numel() for p in model.parameters())
            step_time[method], cpu_time[method] = time_train_steps(model, batches)
        for method in args.methods:
            rel = f"{params[method] / params['qcnet'] - 1:+.1%}" if "qcnet" in params else ""
            print(
                f"{preset:8s} {method:9s} {params[method]:10,d} {rel:>9s} "
                f"{step_time[method]:8.3f} {batch / step_time[method]:9.2f} "
                f"{cpu_time[method]:10.3f} {batch / cpu_time[method]:12.2f}"
            )
        if "pctp" in step_time and "qcnet" in step_time:
            print(
                f"{preset:8s} PCTP/QCNet step-time ratio: wall {step_time['pctp'] / step_time['qcnet']:.2f}, "
                f"cpu {cpu_time['pctp'] / cpu_time['qcnet']:.2f}"
            )
        if preset == "paper" and "qcnet" in params:
            print(
                f"paper qcnet params vs QCNet 7,660,673: {params['qcnet'] / QCNET_REFERENCE_PARAMS - 1:+.2%}"
            )
        print()


if __name__ == "__main__":
    main()
