"""Feature building speed: ms per scenario on one core (read Parquet + read map + features), and the
ratio to QCNet's ~76 ms per scenario (its ``process`` step; the target is >= 10x, i.e. <= 7.6 ms).

    python benchmarks/bench_features.py --data DIR [--split train] [--limit 200]

Stages are timed in CPU time of this process (``time.process_time``): on the shared 2-core machine
wall time mostly measures the other jobs. The wall-clock total is printed beside it.
Without ``--data`` it times the hand-made test scenarios (small maps: a lower bound on the cost).
Also times the whole parallel cache build with ``--workers`` processes.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pctp_sumo.data.cache import ensure_cache
from pctp_sumo.data.features import build_features
from pctp_sumo.data.reader import list_scenarios, read_map, read_scenario

QCNET_MS = 76.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--split", default="train")
    ap.add_argument("--limit", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tmp = None
    if args.data is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from av2_fixtures import write_dataset

        tmp = tempfile.TemporaryDirectory()
        args.data = write_dataset(Path(tmp.name), {args.split: min(args.limit, 100)})
        print("no --data: timing the hand-made test scenarios")
    files = list_scenarios(args.data, args.split)[: args.limit]
    stages = {"read_parquet": [], "read_map": [], "features": []}
    walls = []
    sizes = []
    clock = time.process_time
    for _ in range(args.repeat):
        for kind in stages:
            stages[kind].append(0.0)
        w0 = time.perf_counter()
        for f in files:
            t0 = clock()
            sc = read_scenario(f.parquet)
            t1 = clock()
            m = read_map(f.map_json)
            t2 = clock()
            feats = build_features(sc, m)
            t3 = clock()
            stages["read_parquet"][-1] += t1 - t0
            stages["read_map"][-1] += t2 - t1
            stages["features"][-1] += t3 - t2
            sizes.append((len(feats.agent_type), len(feats.polygon_type), len(feats.point_type)))
        walls.append(time.perf_counter() - w0)
    n = len(files)
    best = {k: min(v) / n * 1e3 for k, v in stages.items()}
    total = sum(best.values())
    a, m_, p = np.mean(sizes, axis=0)
    print(
        f"{n} scenarios from {args.data}/{args.split}: mean {a:.0f} agents, {m_:.0f} polygons, {p:.0f} points"
    )
    for k, v in best.items():
        print(f"  {k:13s} {v:7.2f} ms/scenario")
    print(
        f"  total         {total:7.2f} ms/scenario CPU (one core, best of {args.repeat}); "
        f"wall {min(walls) / n * 1e3:.2f} ms/scenario"
    )
    print(f"  QCNet ~{QCNET_MS:.0f} ms/scenario -> {QCNET_MS / total:.1f}x faster (target >= 10x)")
    with tempfile.TemporaryDirectory() as cache_root:
        t0 = time.perf_counter()
        ensure_cache(args.data, args.split, workers=args.workers, cache_root=cache_root)
        dt = time.perf_counter() - t0
    print(
        f"  cache build of all {len(list_scenarios(args.data, args.split))} scenarios with "
        f"{args.workers} workers: {dt:.2f} s"
    )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
