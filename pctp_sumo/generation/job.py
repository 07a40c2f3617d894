"""One work unit: simulate one run and export its scenarios, atomically.

A run is staged under ``<out>/.staging/<run_id>/`` (SUMO inputs, scenario folders, manifest shard),
then its scenario folders are renamed into ``<out>/<split>/`` and finally its shard into
``<out>/.runs/<run_id>.parquet``, the marker that the run is done. A run killed at any point leaves no
marker, so a rerun redoes it; since a run's output depends only on its task, redoing it rewrites the
same bytes, and a scenario folder left from an interrupted move is simply replaced.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from pctp_sumo.generation.mapcache import network_map
from pctp_sumo.generation.recipe import DatasetRecipe
from pctp_sumo.scenarios.export import write_scenario_files
from pctp_sumo.scenarios.manifest import write_shard
from pctp_sumo.scenarios.record import RunRecord
from pctp_sumo.scenarios.windows import PreparedRun, WindowRecipe, cut_scenarios
from pctp_sumo.sim.demand import write_demand
from pctp_sumo.sim.networks import NetworkRecipe, build_network
from pctp_sumo.sim.packaged import shipped_routes
from pctp_sumo.sim.runner import simulate


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs; picklable, so any process (or Ray node) can execute it."""

    run_id: str
    split: str
    run_index: int
    network: NetworkRecipe
    seed: int
    quota: int
    recipe: DatasetRecipe
    out: Path


def _more_steps(steps: int, count: int, quota: int, w: WindowRecipe) -> int:
    """Steps to record further so that a run with ``count`` scenarios in ``steps`` reaches ``quota``
    (0 once it has): the shortfall in windows at the yield per window so far, plus 10 %, so that one
    extension usually suffices (each costs a full snapshot and window choice) without overshooting."""
    if count >= quota:
        return 0
    windows = max((steps - w.steps) // w.stride + 1, 1)
    if count == 0:
        return max(steps // 2, w.stride)
    return math.ceil((quota - count) * windows / count * 1.1) * w.stride


def run_demand(
    recipe: DatasetRecipe, network: NetworkRecipe, net: Path, seed: int, end_s: float, folder: Path
) -> list[Path]:
    """The SUMO route files of one run on ``network`` (built as ``net``): the recipe's randomTrips
    demand for it, and its shipped calibrated routes where it has them."""
    own = shipped_routes(network.kind, network.path, network.name)
    shipped = None if own is None else (own, recipe.shipped_for(network.name))
    return write_demand(net, recipe.demand_for(network.name), seed, end_s, folder, shipped=shipped)


def execute(task: RunTask) -> tuple[str, int]:
    """Run the task; return (run_id, scenarios written)."""
    recipe, out = task.recipe, task.out
    staging = out / ".staging" / task.run_id
    shutil.rmtree(staging, ignore_errors=True)
    (staging / "sumo").mkdir(parents=True)
    try:
        net = build_network(task.network)
        netmap = network_map(net)
        record_s = recipe.record_s_for(task.quota, task.split)
        window = recipe.window_for(task.split)
        routes = run_demand(
            recipe, task.network, net, task.seed, recipe.warmup_s + record_s, staging / "sumo"
        )
        prepared: list[PreparedRun] = []

        def more(r: RunRecord) -> int:
            prepared[:] = [PreparedRun(r, window, task.seed)]
            return _more_steps(r.num_steps, prepared[0].count, task.quota, window)

        rec = simulate(
            net, routes, task.seed, recipe.warmup_s, record_s, more=more,
            max_record_s=record_s * recipe.record_limit / recipe.record_margin,
        )  # fmt: skip
        assert rec is not None
        prefix = f"{recipe.split_digest(task.split)}/{task.run_id}"
        staged = staging / task.split
        infos = []
        for scenario, points, info in cut_scenarios(
            rec, window, prefix, task.network.name, task.seed, task.quota, prepared[0]
        ):
            map_bytes = netmap.local_map_json(points, window.map_radius)
            write_scenario_files(staged / scenario.scenario_id, scenario, map_bytes)
            infos.append(info)
        shard = staging / "shard.parquet"
        write_shard(
            shard, infos, split=task.split, network=task.network.name, run_id=task.run_id,
            run_seed=task.seed, history=window.history, future=window.future,
            recorded_steps=rec.num_steps,
        )  # fmt: skip
        final = out / task.split
        final.mkdir(parents=True, exist_ok=True)
        for info in infos:
            target = final / info.scenario_id
            if target.exists():
                shutil.rmtree(target)
            os.replace(staged / info.scenario_id, target)
        (out / ".runs").mkdir(exist_ok=True)
        os.replace(shard, out / ".runs" / f"{task.run_id}.parquet")
        return task.run_id, len(infos)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
