"""bf16 autocast against fp32 on fresh batches, interleaved: the speed ``train.precision = "auto"``
buys on this machine.

    python benchmarks/bench_precision.py --data data/demo --preset paper --batch 4 --steps 24
    python benchmarks/bench_precision.py --data data/demo --preset small --batch 16 --steps 48

Two copies of the same model (same seed) train side by side, one under CPU bf16 autocast and one in
fp32, each step on the same batch, in alternating order; every batch is new, as in training. That
matters on CPU: oneDNN builds a bf16 kernel for each new matrix shape, so timing a few repeated
batches overstates bf16 (``pctp_sumo.model.layers.linear`` pads rows so that shapes repeat, and the
first steps pay for building them). Prints s/step per quarter of the run and the bf16 speed-up per
quarter; the later quarters are the steady state.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import open_split
from pctp_sumo.model import build_model
from pctp_sumo.training.config import preset
from pctp_sumo.training.loop import param_groups, to_float32

PRECISIONS = ("fp32", "bf16")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--method", default="pctp")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--steps", type=int, default=24, help="fresh batches (a multiple of 4)")
    ap.add_argument("--horizon", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scenes = open_split(args.data, "train")
    run = preset(args.preset)
    loader = DataLoader(
        scenes,
        batch_size=args.batch,
        shuffle=True,
        generator=torch.Generator().manual_seed(0),
        collate_fn=functools.partial(Batch.collate, horizon=args.horizon),
    )
    batches: list[Batch] = []
    while len(batches) < args.steps:
        batches += list(loader)
    models = {}
    for precision in PRECISIONS:
        torch.manual_seed(0)
        cfg = dataclasses.replace(run.model, method=args.method)
        model = build_model(cfg, num_history=scenes.num_history, horizon=args.horizon)
        models[precision] = (model, torch.optim.AdamW(param_groups(model, 1e-4), lr=1e-4, fused=True))
    seconds: dict[str, list[float]] = {p: [] for p in PRECISIONS}
    for i, batch in enumerate(batches[: args.steps]):
        for precision in PRECISIONS if i % 2 else PRECISIONS[::-1]:
            model, opt = models[precision]
            t0 = time.perf_counter()
            bf16 = precision == "bf16"
            with torch.autocast("cpu", torch.bfloat16) if bf16 else contextlib.nullcontext():
                pred = model(batch)
            loss, _ = model.loss(batch, to_float32(pred))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            seconds[precision].append(time.perf_counter() - t0)
    q = max(1, args.steps // 4)
    quarters = {p: [sum(v[i * q : (i + 1) * q]) / q for i in range(4)] for p, v in seconds.items()}
    print(f"{args.preset} {args.method}, batch {args.batch}, {args.steps} fresh batches, {args.threads} thr.")
    for p in PRECISIONS:
        print(f"  {p} s/step per quarter: " + "  ".join(f"{x:.3f}" for x in quarters[p]))
    ratios = [f / b for f, b in zip(quarters["fp32"], quarters["bf16"])]
    print("  bf16 speed-up per quarter: " + "  ".join(f"{r:.2f}x" for r in ratios))
    late = sum(seconds["fp32"][q:]) / sum(seconds["bf16"][q:])
    print(f"  bf16 speed-up after the first quarter: {late:.2f}x")


if __name__ == "__main__":
    main()
