"""Dropout's forward + backward on CPU: ``F.dropout`` (a ``bernoulli_`` float mask) against
``pctp_sumo.model.layers.dropout`` (one 64-bit draw per four elements, a float mask), at the shapes
of a ``paper`` training step (batch 4): the feed-forward's N × 4H activations and the per-edge
attention weights. Prints milliseconds per call and the speed-up; the two are timed alternately,
and each keeps its fastest round.

    python benchmarks/bench_dropout.py [--threads 2] [--p 0.1] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F

from pctp_sumo.model.layers.dropout import dropout

SHAPES = {
    "agent tokens x 4H (6,700 x 512)": (6700, 512),
    "per-pivot queries x 4H (2,880 x 512)": (2880, 512),
    "pl2a edge weights (125,741 x 1 x 8)": (125741, 1, 8),
}


def ms_per_call(f: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, n: int = 10) -> float:
    """Milliseconds per forward + backward of ``f(x)`` (after 2 untimed calls)."""
    g = torch.ones_like(x)
    for _ in range(2):
        f(x).backward(g)
    t0 = time.perf_counter()
    for _ in range(n):
        f(x).backward(g)
    return (time.perf_counter() - t0) / n * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--p", type=float, default=0.1)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rounds = f"fastest of {args.rounds} alternated rounds"
    print(f"{args.threads} threads, p = {args.p}; forward + backward, {rounds}")
    print("shape: F.dropout ms, ours ms (speed-up)")
    for name, shape in SHAPES.items():
        x = torch.randn(shape, requires_grad=True)
        ref, ours = float("inf"), float("inf")
        for _ in range(args.rounds):
            ref = min(ref, ms_per_call(lambda t: F.dropout(t, args.p, True), x))
            ours = min(ours, ms_per_call(lambda t: dropout(t, args.p, True), x))
        print(f"  {name}: {ref:.2f}, {ours:.2f} ({ref / ours:.1f}x)")


if __name__ == "__main__":
    main()
