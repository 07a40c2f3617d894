"""Generation speed: scenarios/s with 1 and 2 workers, and the ratio to plain SUMO on the same traffic.

    python benchmarks/bench_generate.py [--scenarios 1200] [--recipe datasets/av2mix.toml] [--workers 2]
    python benchmarks/bench_generate.py --versus datasets/cities.toml [--recipe default] [--scenarios 200]

``--versus OTHER``: generate the same number of scenarios from the recipe and from OTHER, one worker
each, alternately in this one run, and print OTHER's speed as a ratio of the recipe's (``default`` is
the embedded default recipe).

"Plain SUMO" re-runs the simulations of the 1-worker dataset (same networks, demand, seeds, warm-up
and recorded lengths, from its manifest) under libsumo with no queries and no output, one after
another in this process; the ratio compares it with that 1-worker generation (same CPU budget), in
wall time and in CPU time (the machine may be shared). Network builds are cached before timing.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from pctp_sumo.data.manifest import read_manifest
from pctp_sumo.generation import generate
from pctp_sumo.generation.job import run_demand
from pctp_sumo.generation.recipe import load_recipe
from pctp_sumo.sim.networks import build_network, resolve_network
from pctp_sumo.sim.runner import simulate

REPO = Path(__file__).resolve().parents[1]


def cpu_now() -> float:
    """CPU seconds of this process and its finished children (duarouter, netconvert)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def plain_sumo_seconds(recipe_path: str | None, dataset: Path) -> tuple[float, float, float, int]:
    """Re-simulate exactly the runs that generated ``dataset`` (same network, demand, seed, warm-up and
    recorded length, read from its manifest) with no queries and no output, one after another here.

    Returns (wall s of the simulations, their CPU s, wall s writing their demand, runs).
    """
    recipe, base = load_recipe(recipe_path)
    nets = {n.name: n for n in (resolve_network(ref, base) for ref in recipe.networks)}
    runs = read_manifest(dataset)
    if runs is None:
        raise SystemExit(f"{dataset}: no manifest.parquet; generate the dataset first")
    runs = runs.groupby("run_id", sort=True).first()
    sim_s = demand_s = cpu_s = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for run_id, r in runs.iterrows():
            net = build_network(nets[r.network])
            d = Path(tmp) / str(run_id)
            d.mkdir()
            record_s = r.run_recorded_steps / 10.0
            t0 = time.perf_counter()
            routes = run_demand(recipe, nets[r.network], net, int(r.run_seed), recipe.warmup_s + record_s, d)
            t1, c1 = time.perf_counter(), cpu_now()
            simulate(net, routes, int(r.run_seed), recipe.warmup_s, record_s, plain=True)
            sim_s += time.perf_counter() - t1
            cpu_s += cpu_now() - c1
            demand_s += t1 - t0
    return sim_s, cpu_s, demand_s, len(runs)


def timed_generate(
    recipe: str | None, scenarios: int, workers: int, out: Path
) -> tuple[float, float, int, int]:
    """(wall s, CPU s of this process and children — meaningful for 1 worker, scenarios, bytes)."""
    t0, c0 = time.perf_counter(), cpu_now()
    summary = generate(recipe, out, scenarios=scenarios, workers=workers, progress=False)
    return time.perf_counter() - t0, cpu_now() - c0, summary["scenarios"], summary["disk_bytes"]


def versus(recipe: str | None, other: str | None, scenarios: int, rounds: int = 2) -> None:
    """Scenarios/s of ``other`` against ``recipe``, one worker each, alternating over ``rounds``
    (so that a change in the machine's load hits both alike), networks built before timing."""
    names = [recipe or "<embedded default>", other or "<embedded default>"]
    wall, cpu, count = [0.0, 0.0], [0.0, 0.0], [0, 0]
    tmp = Path(tempfile.mkdtemp(prefix="bench-gen-"))
    try:
        for i, r in enumerate((recipe, other)):
            timed_generate(r, min(scenarios, 12), 1, tmp / f"warm{i}")
        for k in range(rounds):
            for i, r in enumerate((recipe, other)):
                w, c, n, _ = timed_generate(r, scenarios, 1, tmp / f"r{k}-{i}")
                wall[i], cpu[i], count[i] = wall[i] + w, cpu[i] + c, count[i] + n
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for i in (0, 1):
        print(f"{names[i]}: {count[i]} scenarios in {wall[i]:.2f} s = {count[i] / wall[i]:.2f} scenarios/s "
              f"({count[i] / cpu[i]:.2f} scenarios per CPU second), 1 worker")  # fmt: skip
    speed, per_cpu = (count[1] / wall[1]) / (count[0] / wall[0]), (count[1] / cpu[1]) / (count[0] / cpu[0])
    print(f"ratio {names[1]} / {names[0]}: {speed:.2f}x scenarios/s wall, {per_cpu:.2f}x per CPU second")
    print(f"load average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", default=str(REPO / "datasets" / "av2mix.toml"), help="dataset recipe")
    ap.add_argument("--scenarios", type=int, default=1200, help="total, split as the recipe says")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--versus", default=None, help="a second recipe to compare with (see above)")
    args = ap.parse_args()
    if args.versus is not None:
        recipe, other = (None if r == "default" else r for r in (args.recipe, args.versus))
        print(f"cpus={os.cpu_count()} scenarios={args.scenarios} per recipe and round, 2 rounds")
        versus(recipe, other, args.scenarios)
        return
    print(f"cpus={os.cpu_count()} recipe={args.recipe or '<embedded default>'} scenarios={args.scenarios}")
    tmp = Path(tempfile.mkdtemp(prefix="bench-gen-"))
    try:
        # build/cache networks and warm the OS file cache outside the timings
        timed_generate(args.recipe, min(args.scenarios, 12), 1, tmp / "warm")
        t1, c1, n1, disk = timed_generate(args.recipe, args.scenarios, 1, tmp / "one")
        print(f"generate, 1 worker : {n1} scenarios in {t1:.2f} s = {n1 / t1:.1f} scenarios/s "
              f"({c1:.2f} CPU s = {n1 / c1:.1f} scenarios per CPU second)")  # fmt: skip
        sim_s, sim_cpu, demand_s, runs = plain_sumo_seconds(args.recipe, tmp / "one")
        print(f"plain SUMO (no queries, no output), the same {runs} runs in one process: {sim_s:.2f} s wall, "
              f"{sim_cpu:.2f} s CPU (+ {demand_s:.2f} s for randomTrips/duarouter)")  # fmt: skip
        tw, _, nw, _ = timed_generate(args.recipe, args.scenarios, args.workers, tmp / "many")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"generate, {args.workers} workers: {nw} scenarios in {tw:.2f} s = {nw / tw:.1f} scenarios/s "
          f"(speed-up {t1 / tw:.2f}x)")  # fmt: skip
    print(f"ratio generate(1 worker) / plain SUMO: {t1 / sim_s:.2f}x wall, {c1 / sim_cpu:.2f}x CPU "
          f"(/ plain SUMO + demand: {t1 / (sim_s + demand_s):.2f}x wall)")  # fmt: skip
    print(f"load average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"disk: {disk / n1 / 1e3:.0f} kB per scenario; 250,000 scenarios at {nw / tw:.0f}/s "
          f"would take {250_000 / (nw / tw) / 60:.0f} min")  # fmt: skip


if __name__ == "__main__":
    main()
