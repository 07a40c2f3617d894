"""``pctp-sumo sweep SPEC --dry-run``: the cells a sweep would run, each with its optimizer steps and
a time estimate from a measured per-step cost, and the total; nothing is trained or written except
the feature cache the measurement reads.

A budget cell's steps are what it adds to its run: the trunk from the budget before to its own, and
its cool-down branch; so a run's budget cells sum to the steps the run trains.

A cell's per-step cost is, in order: the median over this sweep's finished cells of the same method
and horizon (their training seconds over their steps), else a measurement of a few steps of its
config on the dataset here (``pctp_sumo.training.steptime``) or, before the dataset exists, on a few
scenes generated from its recipe into the cache, else unknown (neither a dataset nor a recipe). The
estimate covers training steps only: validation, scoring and generating a missing dataset come on top.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pctp_sumo.constants import CELL_RUN_DIR, CHECKPOINT_DIR, DATASET_INFO_FILE, METRICS_FILE
from pctp_sumo.sweep.spec import Cell, SweepSpec


@dataclass(frozen=True)
class CellEstimate:
    """One cell in a dry run: state, planned optimizer steps (None: unknown), seconds per step and
    where that cost came from."""

    key: str
    state: str  # "done", "partial" or "to run"
    steps: int | None
    step_seconds: float | None
    source: str

    @property
    def seconds(self) -> float | None:
        if self.state == "done":
            return 0.0
        if self.steps == 0:
            return 0.0
        if self.steps is None or self.step_seconds is None:
            return None
        return self.steps * self.step_seconds


def _train_scenes(spec: SweepSpec, data: Path) -> int | None:
    """Train scenes of the dataset if it exists, else of the recipe that would make it."""
    info = data / DATASET_INFO_FILE
    if info.is_file():
        return int(json.loads(info.read_text())["scenarios"]["train"])
    if (data / "train").is_dir():
        return sum(1 for p in (data / "train").iterdir() if p.is_dir())
    if spec.data.recipe is None:
        return None
    from pctp_sumo.generation.recipe import load_recipe, with_overrides

    recipe, _ = load_recipe(spec.data.recipe)
    return with_overrides(recipe, spec.data.scenarios, spec.data.seed).scenarios.train


SAMPLE_SCENES = 12  # scenes generated from the recipe to measure a step on when there is no dataset


def _sample(spec: SweepSpec) -> Path | None:
    """A few scenes of the spec's recipe in ``<cache>/dry-run/<digest>`` (made once), or None
    without a recipe."""
    if spec.data.recipe is None:
        return None
    from pctp_sumo.fileio import cache_dir
    from pctp_sumo.generation import generate
    from pctp_sumo.generation.recipe import load_recipe, with_overrides

    recipe, _ = load_recipe(spec.data.recipe)
    recipe = with_overrides(recipe, SAMPLE_SCENES, spec.data.seed)
    out = cache_dir() / "dry-run" / recipe.digest()
    if not (out / DATASET_INFO_FILE).is_file():
        generate(spec.data.recipe, out, scenarios=SAMPLE_SCENES, seed=spec.data.seed, progress=False)
    return out


def _measured(runs: Path, cells: dict[str, Cell]) -> dict[tuple[str, int], float]:
    """(method, horizon) → median seconds per step over the finished cells in ``runs``."""
    per: dict[tuple[str, int], list[float]] = {}
    for key, cell in cells.items():
        f = runs / key / METRICS_FILE
        if not f.is_file():
            continue
        try:
            m = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if m.get("steps"):
            per.setdefault((cell.method, cell.horizon), []).append(m["train_seconds"] / m["steps"])
    return {k: statistics.median(v) for k, v in per.items()}


def estimate_cells(
    spec: SweepSpec,
    cells: dict[str, Cell],
    runs: Path,
    data: Path,
    cell_config: Callable[[SweepSpec, Cell], dict[str, Any]],
) -> list[CellEstimate]:
    """Each cell's estimate; ``cell_config`` gives a cell's training config (the sweep's)."""
    from pctp_sumo.training.config import resolve_config, total_steps
    from pctp_sumo.training.fit import epoch_steps

    n_train = _train_scenes(spec, data)
    finished = _measured(runs, cells)
    # no dataset yet: measure on a few scenes of its recipe, generated once into the cache
    sample = data if (data / "train").is_dir() else _sample(spec)
    here: dict[tuple[str, int], float] = {}
    out = []
    for key, cell in cells.items():
        config = cell_config(spec, cell)
        t = resolve_config(config, horizon=cell.horizon, seed=cell.seed).train
        state = "done" if (runs / key / METRICS_FILE).is_file() else "to run"
        if state == "to run" and (runs / cell.run_key / CELL_RUN_DIR / CHECKPOINT_DIR).is_dir():
            state = "partial"
        if cell.method == "cv":
            out.append(CellEstimate(key, state, 0, 0.0, "no weights: evaluated only"))
            continue
        if cell.budget:
            steps: int | None = budget_cell_steps(t.cooldowns, t.cooldown_fraction, cell.budget)
        else:
            steps = (
                None if n_train is None else total_steps(t, epoch_steps(t, math.ceil(n_train / t.batch_size)))
            )
        cost, source = finished.get((cell.method, cell.horizon)), "finished cells"
        if cost is None and state != "done" and sample is not None:
            if (cell.method, cell.horizon) not in here:
                from pctp_sumo.training.steptime import measure_step_seconds

                here[(cell.method, cell.horizon)] = measure_step_seconds(sample, config, cell.horizon)
            cost = here[(cell.method, cell.horizon)]
            source = "measured here" if sample == data else "measured here on sample scenes of the recipe"
        if cost is None:
            source = "unknown: no dataset and no recipe to measure on"
        out.append(CellEstimate(key, state, steps, cost, source))
    return out


def budget_cell_steps(cooldowns: tuple[int, ...], fraction: float, budget: int) -> int:
    """Optimizer steps a WSD run's budget cell adds: its trunk segment (from the branch point before
    ``budget``) and its cool-down branch."""
    from pctp_sumo.training.schedule import cooldown_steps

    before = max((s for s in cooldowns if s < budget), default=0)
    return budget - before + cooldown_steps(budget, fraction)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def dry_run_lines(spec: SweepSpec, estimates: list[CellEstimate], data: Path, workers: int) -> list[str]:
    """The dry run as printed: one line per cell, then the total and what it leaves out."""
    width = max(len(e.key) for e in estimates)
    lines = []
    for e in estimates:
        steps = "?" if e.steps is None else str(e.steps)
        cost = "" if e.step_seconds is None else f" × {e.step_seconds:.3f} s/step"
        secs = e.seconds
        total = "?" if secs is None else _duration(secs)
        lines.append(f"  {e.key:<{width}}  {e.state:<7}  {steps:>6} steps{cost} = {total} ({e.source})")
    todo = [e for e in estimates if e.state != "done"]
    known = [e.seconds for e in todo if e.seconds is not None]
    unknown = len(todo) - len(known)
    head = f"{len(estimates)} cells: {len(estimates) - len(todo)} done, {len(todo)} to run"
    lines.insert(0, head)
    total = sum(known)
    tail = (
        f"estimate: {_duration(total)} of training for {len(known)} of the {len(todo)} cells to run, "
        f"about {_duration(total / max(1, workers))} of wall time on {workers} worker(s); validation, "
        "scoring" + ("" if (data / "train").is_dir() else " and generating the dataset") + " come on top"
    )
    if unknown:
        tail += (
            f"; {unknown} cell(s) have no per-step cost (no dataset at {data} and no recipe to measure on)"
        )
    lines.append(tail)
    return lines
