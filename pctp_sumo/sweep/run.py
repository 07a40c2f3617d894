"""``pctp-sumo sweep SPEC``: train and evaluate a grid of horizons × methods × pivot schedules ×
ablation switches × seeds on one dataset, then write a report folder.

A spec (``eval/NAME.toml``, loaded strictly into ``SweepSpec``) names one dataset recorded with the
longest horizon; every shorter horizon is cut from the same scenarios, so all cells see identical data.
The grid is three families of cells, which share runs where their settings coincide:

- **methods**: every method at every horizon, PCTP with the default ``schedule``;
- **schedules**: PCTP with each schedule of ``schedules`` (given at ``schedule_horizon`` steps and
  scaled to each horizon with ``pctp_sumo.model.pivots.scale_schedule``);
- **ablations**: PCTP with each set of Table-4 switches (``use_pp``/``use_msp``/``use_ptp``).

Each cell lives in ``<runs>/<key>/`` (``run/`` is the training run, ``metrics.json`` marks it done;
``runs`` defaults to ``$PCTP_SUMO_CACHE/sweeps/<spec name>``, by default ``~/.cache/pctp-sumo/sweeps/``,
outside the checkout, so a fresh clone resumes the same cells), the report in ``<runs>/report``,
or ``--out`` (which must hold no git-tracked files), or ``--report-to`` (e.g. to replace a committed
report); ``pctp_sumo.sweep.destination``. A rerun skips finished cells and resumes an
interrupted one; ``--report-only`` rebuilds the report from the finished cells, or, where the
cells' folders are absent (a fresh clone), from the rows and metrics archived in the report folder
(``pctp_sumo.sweep.archive``). Paths in the spec are
relative to the current directory.

With ``budgets``, each trained cell is one warmup-stable-decay run (``<runs>/<run key>/run/``) with a
cool-down branch per budget, each branch scored as its own cell (``<runs>/<run key>-b<budget>/``);
cells run budget by budget, so an interrupted sweep has every cell of its smaller budgets.

A finished cell also keeps ``rows.parquet``: the K = 6 metrics of every scored agent of the scored
split, flagged focal or not, which the report pairs across cells (``pctp_sumo.metrics.paired``);
its ``metrics.json`` has the scored rows' per-step (0.1 s) errors (``step_diagnostics``, as ``eval``).
``workers > 1`` trains that many cells side by side on a process pool (give each
``train.threads = 1``); each invocation's wall time is appended to ``<runs>/sweep_log.json``.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import signal
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pctp_sumo.constants import (
    CELL_ROWS_FILE,
    CELL_RUN_DIR,
    CHECKPOINT_DIR,
    LAST_CHECKPOINT,
    METRICS_FILE,
    RUN_CONFIG_FILE,
    RUN_LOG_FILE,
    SWEEP_LOG_FILE,
)
from pctp_sumo.data.manifest import has_manifest, read_manifest
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.run_eval import focal_behaviours, step_diagnostics
from pctp_sumo.fileio import atomic_path, atomic_write, cache_dir, writable_dir
from pctp_sumo.metrics import MetricsRecord, score_predictions
from pctp_sumo.overrides import Override
from pctp_sumo.resources import SPEC, resolve
from pctp_sumo.sweep import archive
from pctp_sumo.sweep.dataset import check_dataset
from pctp_sumo.sweep.destination import report_folder
from pctp_sumo.sweep.estimate import dry_run_lines, estimate_cells
from pctp_sumo.sweep.invocations import append_invocation
from pctp_sumo.sweep.ray_cells import run_cells_on_ray
from pctp_sumo.sweep.result import CellResult, read_cell_json, read_cell_result, write_cell_result
from pctp_sumo.sweep.spec import Cell, SweepSpec, cell_config, load_spec, plan, steps


def _write_json(path: Path, data: Any) -> None:
    atomic_write(path, json.dumps(data, indent=2))


def _recorded_future(data: Path, split: str) -> int:
    from pctp_sumo.data.reader import list_scenarios, read_scenario

    first = list_scenarios(data, split)[0]
    sc = read_scenario(first.parquet)
    return sc.num_timestamps - sc.num_observed


def ensure_data(spec: SweepSpec, spec_path: Path, progress: bool) -> Path:
    """The dataset folder, generated from the recipe when it has no manifest yet (resumable)."""
    data = Path(spec.data.path)
    if not has_manifest(data):
        if spec.data.recipe is None:
            raise PctpError(f"{spec_path}: data.path = {data} has no dataset and no data.recipe to make one")
        from pctp_sumo.generation import generate

        generate(
            recipe_path=spec.data.recipe,
            out=data,
            scenarios=spec.data.scenarios,
            workers=spec.data.workers,
            seed=spec.data.seed,
            backend="local",
            progress=progress,
        )
    check_dataset(spec, spec_path, data)  # another recipe's or another size's data is refused
    longest = max(steps(s) for s in spec.horizons_s)
    recorded = _recorded_future(data, spec.split)
    if recorded < longest:
        raise PctpError(
            f"{spec_path}: the longest horizon ({longest} steps) exceeds the {recorded} future steps "
            f"recorded in {data}; record a longer future or drop that horizon"
        )
    return data


def _train_seconds(run_dir: Path, fallback: float, after_step: int = -1) -> float:
    """The run's training time over all its invocations (sum of ``log.csv``'s per-epoch ``time_s``;
    a cool-down branch's log holds its trunk's epochs up to the branch point too), of the epochs that
    end after ``after_step``."""
    from pctp_sumo.training.checkpoint import read_log_csv

    times = [
        float(r["time_s"])
        for r in read_log_csv(run_dir / RUN_LOG_FILE)
        if r.get("time_s") and int(float(r["step"])) > after_step
    ]
    return sum(times) if times else fallback


def cell_settings(spec: SweepSpec, cell: Cell, data: Path) -> dict[str, Any]:
    """Everything that decides a cell's numbers besides its key; a finished cell is reused only if
    these are unchanged."""
    return {
        "config": cell_config(spec, cell),
        "data": str(data),
        "split": spec.split,
        "all_scored": spec.all_scored,
    }


def _check_settings(cell_dir: Path, settings: dict[str, Any]) -> None:
    """Record a cell's settings on first use; PctpError if an existing cell was made with others."""
    path = cell_dir / "settings.json"
    if path.is_file():
        old = read_cell_json(path)
        changed = sorted(k for k in settings.keys() | old.keys() if old.get(k) != settings.get(k))
        if changed:
            raise PctpError(
                f"{cell_dir}: made with other settings ({', '.join(changed)} changed in the spec); "
                "delete that cell folder to redo it, or set another `runs` folder in the spec"
            )
        return
    cell_dir.mkdir(parents=True, exist_ok=True)
    _write_json(path, settings)


def _check_run_config(spec: SweepSpec, cell: Cell, cell_dir: Path, run_dir: Path | None = None) -> None:
    """PctpError if a cell's run was trained under other model or train settings than the cell's
    config resolves to now. ``settings.json`` records only the spec's overrides, so without this a
    changed model or preset default would reuse cells trained under the old one."""
    from pctp_sumo.training.config import config_changes
    from pctp_sumo.training.runinfo import read_run_info

    run_dir = run_dir or cell_dir / CELL_RUN_DIR
    if not (run_dir / RUN_CONFIG_FILE).is_file():
        return
    diff = config_changes(read_run_info(run_dir).run, cell_config(spec, cell), cell.seed)
    if diff:
        raise PctpError(
            f"{cell_dir}: its run was made with other settings than the cell's config resolves to now "
            f"({diff}); delete that cell folder to redo it, or set another `runs` folder in the spec"
        )


def _focal_tracks(data: Path, split: str) -> dict[str, str]:
    """scenario id → focal track id: from the manifest, or (real AV2 data, no manifest) from the
    scenario files' ``focal_track_id`` column."""
    import pyarrow.parquet as pq

    m = read_manifest(data, ["scenario_id", "focal_track_id"])
    if m is not None and {"scenario_id", "focal_track_id"} <= set(m.columns):
        return dict(zip(m["scenario_id"].astype(str), m["focal_track_id"].astype(str)))

    from pctp_sumo.data.reader import list_scenarios

    out = {}
    for f in list_scenarios(data, split):
        col = pq.read_table(f.parquet, columns=["scenario_id", "focal_track_id"]).slice(0, 1).to_pylist()[0]
        out[str(col["scenario_id"])] = str(col["focal_track_id"])
    return out


def _scene_places(data: Path) -> dict[str, tuple[str, int]]:
    """scenario id → (run id, window start step) from the manifest (empty for real AV2 data)."""
    m = read_manifest(data, ["scenario_id", "run_id", "window_start"])
    if m is None or not {"run_id", "window_start"} <= set(m.columns):
        return {}
    return {str(c): (str(r), int(w)) for c, r, w in zip(m["scenario_id"], m["run_id"], m["window_start"])}


def cell_rows(preds: Any, data: Path, split: str) -> pd.DataFrame:
    """One row per scored agent of a cell's predictions: its K = 6 metrics, whether it is the scene's
    focal agent, the scene's focal behaviour (over the recorded future), and its simulation run and
    window start (the paired intervals' clusters) from the manifest. The paired analysis joins these
    on (scenario_id, track_id) across cells of the same seed."""
    from pctp_sumo.metrics.av2 import row_metrics

    focal = _focal_tracks(data, split)
    places = _scene_places(data)
    behaviour = focal_behaviours(data, preds.scenario_ids) or ["unknown"] * len(preds)
    r6 = row_metrics(preds.loc, preds.prob, preds.target, preds.target_valid, ks=(6,))[6]
    place_cols = (
        {
            "run_id": [places[str(s)][0] for s in preds.scenario_ids],
            "window_start": np.array([places[str(s)][1] for s in preds.scenario_ids], dtype=np.int64),
        }
        if places
        else {}
    )
    return pd.DataFrame(
        {
            "scenario_id": [str(s) for s in preds.scenario_ids],
            **place_cols,
            "track_id": [str(s) for s in preds.track_ids],
            "object_type": [str(s) for s in preds.object_types],
            "is_focal": [focal.get(str(s)) == str(k) for s, k in zip(preds.scenario_ids, preds.track_ids)],
            "focal_behaviour": behaviour,
            "brier_minFDE_6": r6.brier_fde,
            "minFDE_6": r6.fde,
            "minADE_6": r6.ade,
            "MR_6": np.where(r6.scored, r6.miss.astype(float), np.nan),
        }
    )


def _val_curve(run_dir: Path) -> list[dict[str, float]]:
    """(step, val metrics) of every evaluated epoch in ``log.csv``: the learning curve."""
    from pctp_sumo.training.checkpoint import read_log_csv

    curve = []
    for r in read_log_csv(run_dir / RUN_LOG_FILE):
        vals = {k: float(v) for k, v in r.items() if k.startswith("val_") and v not in ("", None)}
        if vals:
            curve.append({"step": int(float(r["step"])), **vals})
    return curve


def run_cell(spec: SweepSpec, cell: Cell, cell_dir: Path, data: Path, progress: bool) -> CellResult:
    """Train (or resume) and evaluate one cell; writes ``rows.parquet`` (every scored agent) and
    ``metrics.json`` (focal agents, or all scored with ``all_scored``) and returns the latter."""
    from pctp_sumo.training import train

    done = cell_dir / METRICS_FILE
    _check_settings(cell_dir, cell_settings(spec, cell, data))
    _check_run_config(spec, cell, cell_dir)
    if done.is_file():
        return read_cell_result(done)
    run_dir = cell_dir / CELL_RUN_DIR
    t0 = time.perf_counter()
    train(
        data=data,
        config=cell_config(spec, cell),
        out=run_dir,
        horizon=cell.horizon,
        device=spec.device,
        seed=cell.seed,
        resume=(run_dir / CHECKPOINT_DIR / LAST_CHECKPOINT).is_file(),
        progress=progress,
    )
    return _score_cell(spec, cell, cell_dir, run_dir, data, time.perf_counter() - t0)


def run_budget_cell(spec: SweepSpec, cell: Cell, runs: Path, data: Path, progress: bool) -> CellResult:
    """Train (or resume) the cell's run up to the cool-down branch at its budget, and score that
    branch as ``run_cell`` scores a run. The run lives in ``<runs>/<run key>/run`` (shared by the
    run's budget cells; branches in its ``cooldown-<step>`` folders), the cell in ``<runs>/<key>``."""
    from pctp_sumo.training import train
    from pctp_sumo.training.schedule import branch_dir

    cell_dir = cell_dir_of(runs, cell)
    trunk = runs / cell.run_key / CELL_RUN_DIR
    _check_settings(cell_dir, cell_settings(spec, cell, data))
    _check_run_config(spec, cell, cell_dir, trunk)
    done = cell_dir / METRICS_FILE
    if done.is_file():
        return read_cell_result(done)
    trunk.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    train(
        data=data,
        config=cell_config(spec, cell),
        out=trunk,
        horizon=cell.horizon,
        device=spec.device,
        seed=cell.seed,
        resume=(trunk / CHECKPOINT_DIR / LAST_CHECKPOINT).is_file(),
        progress=progress,
        until_branch=cell.budget,
    )
    return _score_cell(spec, cell, cell_dir, branch_dir(trunk, cell.budget), data, time.perf_counter() - t0)


def cell_dir_of(runs: Path, cell: Cell) -> Path:
    return runs / cell.key


def _score_cell(
    spec: SweepSpec, cell: Cell, cell_dir: Path, run_dir: Path, data: Path, train_s: float
) -> CellResult:
    """Score ``run_dir``'s best checkpoint for ``cell``: ``rows.parquet`` and ``metrics.json``."""
    from pctp_sumo.training import predict

    t0 = time.perf_counter()
    scored = predict(run_dir, split=spec.split, data=data, all_scored=True, device=spec.device)
    rows = cell_rows(scored, data, spec.split)
    preds = scored if spec.all_scored else scored.subset(rows["is_focal"].to_numpy())
    table = score_predictions(preds, focal_behaviours(data, preds.scenario_ids))
    eval_s = time.perf_counter() - t0
    with atomic_path(cell_dir / CELL_ROWS_FILE) as tmp:
        rows.to_parquet(tmp, index=False)
    result = CellResult(
        key=cell.key,
        cell=dataclasses.asdict(cell),
        metrics=MetricsRecord.from_table(table, rows=len(preds.scenario_ids)),
        scored_rows=len(rows),
        train_seconds=round(_train_seconds(run_dir, train_s), 1),
        cooldown_seconds=round(_train_seconds(run_dir, 0.0, cell.budget), 1) if cell.budget else 0.0,
        eval_seconds=round(eval_s, 1),
        steps=_steps(run_dir),
        val_curve=tuple(_val_curve(run_dir)),
        step_diagnostics=step_diagnostics(preds.loc, preds.target, preds.target_valid),
    )
    write_cell_result(cell_dir / METRICS_FILE, result)
    return result


def _steps(run_dir: Path) -> int:
    from pctp_sumo.training.checkpoint import read_log_csv

    log = read_log_csv(run_dir / RUN_LOG_FILE)
    return int(float(log[-1]["step"])) if log else 0


def _leave_interrupts_to_the_parent() -> None:
    """Pool workers ignore Ctrl-C (the terminal sends it to the whole process group): otherwise each
    running cell would end as failed with KeyboardInterrupt and its worker would start the next one."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_cell_quietly(spec: SweepSpec, cell: Cell, cell_dir: Path, data: Path) -> CellResult:
    """``run_cell`` in a pool worker or Ray task (no progress bars: several cells share the terminal)."""
    return run_cell(spec, cell, cell_dir, data, progress=False)


def _run_job(spec: SweepSpec, cell: Cell, runs: Path, data: Path, progress: bool) -> CellResult:
    """One cell: a run of its own, or its run's cool-down branch at its budget."""
    if cell.budget:
        return run_budget_cell(spec, cell, runs, data, progress)
    return run_cell(spec, cell, cell_dir_of(runs, cell), data, progress)


def _run_job_quietly(spec: SweepSpec, cell: Cell, runs: Path, data: Path) -> CellResult:
    """``_run_job`` in a pool worker (no progress bars: several cells share the terminal)."""
    return _run_job(spec, cell, runs, data, progress=False)


def run_order(cells: dict[str, Cell]) -> list[Cell]:
    """The order cells are run in: those without a budget in plan order, then the budget cells by
    budget (every run to its first branch, then every run on to the next, ...), so that an
    interrupted sweep has every cell of its smaller budgets."""
    flat = [c for c in cells.values() if not c.budget]
    return flat + sorted((c for c in cells.values() if c.budget), key=lambda c: c.budget)


BACKENDS = ("local", "ray")  # where a sweep's cells run: processes here, or Ray tasks


def default_runs(spec: SweepSpec, spec_path: Path) -> Path:
    """Where a sweep's cells live: the spec's ``runs``, else ``<cache>/sweeps/<spec name>`` outside
    the checkout, so a fresh clone resumes the same cells."""
    if spec.runs is not None:
        return Path(spec.runs).expanduser()
    return cache_dir() / "sweeps" / spec_path.stem


def _run_pool(
    spec: SweepSpec,
    cells: dict[str, Cell],
    runs: Path,
    data: Path,
    results: dict[str, CellResult],
    failed: dict[str, str],
    progress: bool,
    backend: str = "local",
) -> None:
    """The unfinished cells on ``spec.workers`` processes (``backend`` local) or as Ray tasks, in plan
    order; results land as cells end. The feature caches are built first, here, so that no two
    workers build the same one."""
    from pctp_sumo.data.cache import open_split
    from pctp_sumo.training.config import TrainConfig

    history = int(spec.train.get("num_history", TrainConfig.num_history))
    for split in ("train", str(spec.train.get("val_split", "val")), spec.split):
        open_split(data, split, history, progress=progress)
    todo = {}
    for key, cell in cells.items():
        if (runs / key / METRICS_FILE).is_file():
            try:  # a finished cell made under other settings is listed, as a crashed one is
                results[key] = _run_job(spec, cell, runs, data, progress=False)
            except PctpError as e:
                failed[key] = str(e)
        else:
            todo[key] = cell
    if backend == "ray":
        if progress:
            print(f"{len(results)} of {len(cells)} cells done; {len(todo)} to run as Ray tasks", flush=True)
        run_cells_on_ray(spec, todo, runs, data, results, failed, run_cell_quietly)
        return
    if progress:
        print(f"{len(results)} of {len(cells)} cells done; {len(todo)} to run on {spec.workers} processes")
    # spawn: a forked child would inherit this process's torch thread pool and could deadlock in it
    ctx = multiprocessing.get_context("spawn")
    queue = run_order(todo)
    running: dict[Any, Cell] = {}  # future → cell; never two cells of one run at once
    with ProcessPoolExecutor(
        spec.workers, mp_context=ctx, initializer=_leave_interrupts_to_the_parent
    ) as pool:
        try:
            n = 0
            while queue or running:
                busy = {c.run_key for c in running.values()}
                for cell in list(queue):
                    if len(running) >= spec.workers:
                        break
                    if cell.run_key in busy:
                        continue
                    queue.remove(cell)
                    if cell.run_key in failed_runs(failed, todo):  # its run failed at a smaller budget
                        failed[cell.key] = failed_runs(failed, todo)[cell.run_key]
                        continue
                    running[pool.submit(_run_job_quietly, spec, cell, runs, data)] = cell
                    busy.add(cell.run_key)
                if not running:
                    continue
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in finished:
                    cell = running.pop(fut)
                    n += 1
                    try:
                        results[cell.key] = fut.result()
                        msg = f"done ({results[cell.key].train_seconds:.0f} s training)"
                    except Exception as e:  # noqa: BLE001 - a crashed cell is listed; the others go on
                        failed[cell.key] = str(e) if isinstance(e, PctpError) else f"{type(e).__name__}: {e}"
                        msg = f"failed: {failed[cell.key]}"
                    print(f"[{n}/{len(todo)}] {cell.key}: {msg}", flush=True)
        except BaseException:
            # Interrupted: leaving the block would wait for every queued cell (hours). Drop the queue
            # and stop the running cells now; they resume from their last checkpoint on a rerun.
            pool.shutdown(wait=False, cancel_futures=True)
            for child in multiprocessing.active_children():
                child.terminate()
            raise


def failed_runs(failed: dict[str, str], cells: dict[str, Cell]) -> dict[str, str]:
    """run key → the error of a failed cell of that run (its later budgets are not tried)."""
    return {cells[k].run_key: e for k, e in failed.items() if k in cells}


SWEEP_LOG = SWEEP_LOG_FILE


def _log_invocation(runs: Path, started: str, seconds: float, cells_run: int, workers: int) -> None:
    """Append this invocation's wall time to ``<runs>/sweep_log.json``: the study's measured cost
    summed over its (possibly interrupted) runs."""
    append_invocation(
        runs,
        {"started": started, "wall_seconds": round(seconds, 1), "cells_run": cells_run, "workers": workers},
    )


def run_sweep(
    spec_path: str | Path,
    out: str | Path | None = None,
    only_report: bool = False,
    progress: bool = True,
    device: str | None = None,
    overrides: Sequence[Override] = (),
    report_to: str | Path | None = None,
    dry_run: bool = False,
    backend: str = "local",
) -> Path:
    """Run every unfinished cell of the spec (a shipped spec's name or a path, with ``--set``
    ``overrides`` on top) on the ``backend`` (local processes or Ray tasks), then write the report
    to ``out`` (never over git-tracked files), ``report_to`` (anywhere) or ``<runs>/report``;
    returns the report folder. ``device`` (cpu, cuda[:N] or auto) overrides the spec's for training
    and scoring alike; the device never changes which cells count as done. ``dry_run``: print the
    cells and a time estimate, run nothing, and return the runs folder."""
    from pctp_sumo.sweep.report import write_report
    from pctp_sumo.training.device import resolve_device

    if backend not in BACKENDS:
        raise PctpError(f"unknown backend {backend!r}; use {' or '.join(BACKENDS)}")
    if backend == "ray":
        from pctp_sumo.generation.pool import check_backend

        if load_spec(spec_path, overrides).budgets:
            raise PctpError(f"{spec_path}: a spec with budgets runs on the local backend only")

        check_backend(backend)  # Ray missing: one line, before any data is made
    spec_path = resolve(SPEC, spec_path)
    spec = load_spec(spec_path, overrides)
    chosen, why = resolve_device(device or spec.device)
    if why and progress and not only_report:
        print(why, flush=True)
    spec = dataclasses.replace(spec, device=chosen)
    items = plan(spec)
    cells = {it.cell.key: it.cell for it in items}
    runs = default_runs(spec, spec_path)
    out = report_folder(runs, out, report_to)
    writable_dir(out, "report folder", create=False)  # before any cell trains
    if dry_run:
        estimates = estimate_cells(spec, cells, runs, Path(spec.data.path), cell_config)
        print("\n".join(dry_run_lines(spec, estimates, Path(spec.data.path), spec.workers)), flush=True)
        return runs
    results: dict[str, CellResult] = {}
    failed: dict[str, str] = {}
    if only_report:
        archived = archive.read_cells(out)  # the report's own copy: a fresh clone has no cache
        for key in cells:
            f = runs / key / METRICS_FILE
            if f.is_file():
                results[key] = read_cell_result(f)
            elif key in archived:
                results[key] = archived[key]
        if not results:
            raise PctpError(
                f"{runs}: no finished cells to report on, and {out} holds no archived cells; "
                "run the sweep first"
            )
    else:
        data = ensure_data(spec, spec_path, progress)
        started, t0 = time.strftime("%Y-%m-%dT%H:%M:%S"), time.perf_counter()
        before = sum((runs / k / METRICS_FILE).is_file() for k in cells)
        try:
            if spec.workers == 1 and backend == "local":
                for i, cell in enumerate(run_order(cells), 1):
                    key = cell.key
                    state = "done" if (runs / key / METRICS_FILE).is_file() else "running"
                    if progress:
                        print(f"[{i}/{len(cells)}] {key}: {state}", flush=True)
                    if cell.run_key in failed_runs(failed, cells):  # its run failed at a smaller budget
                        failed[key] = failed_runs(failed, cells)[cell.run_key]
                        continue
                    try:
                        results[key] = _run_job(spec, cell, runs, data, progress)
                    except Exception as e:  # noqa: BLE001 - e.g. a loss that turned NaN: listed, the rest go on
                        failed[key] = str(e) if isinstance(e, PctpError) else f"{type(e).__name__}: {e}"
                        print(f"[{i}/{len(cells)}] {key}: failed: {e}", flush=True)
            else:
                _run_pool(spec, cells, runs, data, results, failed, progress, backend)
        finally:  # an interrupted invocation's time counts too
            done = sum((runs / k / METRICS_FILE).is_file() for k in cells)
            _log_invocation(runs, started, time.perf_counter() - t0, done - before, spec.workers)
    # The report is written whatever failed: it lists the failed cells and what they left uncomputed.
    write_report(spec, spec_path, items, results, out, failed, runs=runs)
    if progress:
        print(f"report: {out / 'report.md'} ({len(results)}/{len(cells)} cells)")
    if failed:
        first = next(iter(failed))
        raise PctpError(
            f"{spec_path}: {len(failed)} of {len(cells)} cells failed (first: {first}: {failed[first]}); "
            "rerun the same command to retry them"
        )
    return out
