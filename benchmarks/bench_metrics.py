"""Metric speed on a validation-sized set: 25,000 scenarios × 6 modes × 60 steps (AV2 val size).

Expectation written before measuring: one ``compute_metrics`` call (K = 1 and 6) is a handful of
(S, 6, 60) array passes — ~18 M float64 values — so ~0.1–0.3 s on one core; the horizon-cut version
reuses the per-step errors and should cost about (number of cuts) × the top-K/argmin part, i.e. < 1 s
for 6 cuts. The per-scenario loop over av2's own functions is the reference point (~100× slower).

Run: ``python benchmarks/bench_metrics.py [--scenarios N]``. Prints seconds and ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pctp_sumo.metrics import compute_metrics, metrics_by_horizon


def _best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=25_000)
    parser.add_argument("--av2-sample", type=int, default=1_000, help="scenarios timed with the av2 loop")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    s, m, f = args.scenarios, 6, 60
    gt = np.cumsum(rng.normal(size=(s, f, 2)), axis=1)
    pred = gt[:, None] + np.cumsum(rng.normal(scale=0.5, size=(s, m, f, 2)), axis=2)
    logits = rng.normal(size=(s, m))
    prob = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)

    t_metrics = _best_of(lambda: compute_metrics(pred, prob, gt))
    t_cuts = _best_of(lambda: metrics_by_horizon(pred, prob, gt))
    print(f"compute_metrics      {s} scenarios: {t_metrics:.3f} s ({s / t_metrics:,.0f} scenarios/s)")
    print(f"metrics_by_horizon   {s} scenarios, 6 cuts: {t_cuts:.3f} s ({t_cuts / t_metrics:.1f}x one call)")

    try:
        from av2.datasets.motion_forecasting.eval import metrics as av2m
    except ImportError:
        print("av2 not installed: skipping the per-scenario reference loop")
        return
    n = min(args.av2_sample, s)

    def av2_loop() -> None:
        for i in range(n):
            top = np.argsort(-prob[i])[:6]
            fde = av2m.compute_fde(pred[i, top], gt[i])
            av2m.compute_ade(pred[i, top], gt[i])
            av2m.compute_brier_fde(pred[i, top], gt[i], prob[i, top], normalize=True)
            int(np.argmin(fde))

    t_av2 = _best_of(av2_loop, repeats=1) * s / n
    print(f"av2 per-scenario loop (K=6 only, extrapolated from {n}): {t_av2:.2f} s")
    print(f"ratio av2 loop / compute_metrics: {t_av2 / t_metrics:.0f}x")


if __name__ == "__main__":
    main()
