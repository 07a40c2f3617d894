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
``runs`` defaults to ``runs/sweeps/<spec name>``, outside version control), the report in ``<out>``
(default ``eval/reports/<spec name>`` beside the spec). A rerun skips finished cells and resumes an
interrupted one; ``--report-only`` rebuilds the report from the finished cells. Paths in the spec are
relative to the current directory.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

from pctp_sumo.constants import MANIFEST_FILE
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.run_eval import focal_behaviours, json_ready
from pctp_sumo.evaluation.spec import Cell, SweepSpec, load_spec, plan, steps
from pctp_sumo.fileio import atomic_write
from pctp_sumo.metrics import metric_columns, nested_metrics, score_predictions


def cell_config(spec: SweepSpec, cell: Cell) -> dict[str, Any]:
    """The training config of a cell, in the form ``pctp_sumo.training.train`` accepts (a TOML's
    content: preset plus [model] and [train] overrides)."""
    model = {
        **spec.model,
        "method": cell.method,
        "pivot_schedule": list(cell.schedule),
        "use_pp": cell.use_pp,
        "use_msp": cell.use_msp,
        "use_ptp": cell.use_ptp,
    }
    return {"preset": spec.preset, "model": model, "train": dict(spec.train)}


def _write_json(path: Path, data: Any) -> None:
    atomic_write(path, json.dumps(data, indent=2))


def _read_json(path: Path) -> dict[str, Any]:
    """A cell's own JSON file; a damaged one is an error naming it (deleting the file redoes it)."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PctpError(f"{path}: unreadable ({type(e).__name__}); delete it to redo that cell") from None
    if not isinstance(data, dict):
        raise PctpError(f"{path}: not a JSON object; delete it to redo that cell")
    return data


def _recorded_future(data: Path, split: str) -> int:
    from pctp_sumo.data.reader import list_scenarios, read_scenario

    first = list_scenarios(data, split)[0]
    sc = read_scenario(first.parquet)
    return sc.num_timestamps - sc.num_observed


def ensure_data(spec: SweepSpec, spec_path: Path, progress: bool) -> Path:
    """The dataset folder, generated from the recipe when it has no manifest yet (resumable)."""
    data = Path(spec.data.path)
    if not (data / MANIFEST_FILE).is_file():
        if spec.data.recipe is None:
            raise PctpError(f"{spec_path}: data.path = {data} has no dataset and no data.recipe to make one")
        from pctp_sumo.generation import generate

        generate(
            recipe_path=Path(spec.data.recipe),
            out=data,
            scenarios=spec.data.scenarios,
            workers=spec.data.workers,
            seed=spec.data.seed,
            backend="local",
            progress=progress,
        )
    longest = max(steps(s) for s in spec.horizons_s)
    recorded = _recorded_future(data, spec.split)
    if recorded < longest:
        raise PctpError(
            f"{spec_path}: the longest horizon ({longest} steps) exceeds the {recorded} future steps "
            f"recorded in {data}; record a longer future or drop that horizon"
        )
    return data


def _train_seconds(run_dir: Path, fallback: float) -> float:
    """The run's training time over all its invocations (sum of ``log.csv``'s per-epoch ``time_s``)."""
    from pctp_sumo.training.checkpoint import read_log_csv

    times = [float(r["time_s"]) for r in read_log_csv(run_dir / "log.csv") if r.get("time_s")]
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
        old = _read_json(path)
        changed = sorted(k for k in settings.keys() | old.keys() if old.get(k) != settings.get(k))
        if changed:
            raise PctpError(
                f"{cell_dir}: made with other settings ({', '.join(changed)} changed in the spec); "
                "delete that cell folder to redo it, or set another `runs` folder in the spec"
            )
        return
    cell_dir.mkdir(parents=True, exist_ok=True)
    _write_json(path, settings)


def run_cell(spec: SweepSpec, cell: Cell, cell_dir: Path, data: Path, progress: bool) -> dict[str, Any]:
    """Train (or resume) and evaluate one cell; writes and returns ``metrics.json``'s content."""
    from pctp_sumo.training import predict, train

    done = cell_dir / "metrics.json"
    _check_settings(cell_dir, cell_settings(spec, cell, data))
    if done.is_file():
        return _read_json(done)
    run_dir = cell_dir / "run"
    t0 = time.perf_counter()
    train(
        data=data,
        config=cell_config(spec, cell),
        out=run_dir,
        horizon=cell.horizon,
        device=spec.device,
        seed=cell.seed,
        resume=(run_dir / "checkpoints" / "last.pt").is_file(),
        progress=progress,
    )
    train_s = time.perf_counter() - t0
    preds = predict(run_dir, split=spec.split, data=data, all_scored=spec.all_scored)
    table = score_predictions(preds, focal_behaviours(data, preds.scenario_ids))
    overall = table[table["breakdown"] == "all"]
    nested = nested_metrics(table)
    result = {
        "cell": dataclasses.asdict(cell),
        "key": cell.key,
        "rows": len(preds.scenario_ids),
        "train_seconds": round(_train_seconds(run_dir, train_s), 1),
        "by_cut": {
            str(r["horizon_steps"]): {c: r[c] for c in metric_columns()} for _, r in overall.iterrows()
        },
        **{k: v for k, v in nested.items() if k in ("by_behaviour", "by_object_type")},
    }
    _write_json(done, json_ready(result))
    return result


def run_sweep(
    spec_path: str | Path, out: str | Path | None = None, only_report: bool = False, progress: bool = True
) -> Path:
    """Run every unfinished cell of the spec, then write the report; returns the report folder."""
    from pctp_sumo.evaluation.report import write_report

    spec_path = Path(spec_path)
    spec = load_spec(spec_path)
    out = Path(out) if out is not None else spec_path.parent / "reports" / spec_path.stem
    items = plan(spec)
    cells = {it.cell.key: it.cell for it in items}
    runs = Path(spec.runs) if spec.runs is not None else Path("runs") / "sweeps" / spec_path.stem
    results: dict[str, dict[str, Any]] = {}
    failed: dict[str, str] = {}
    if only_report:
        for key in cells:
            f = runs / key / "metrics.json"
            if f.is_file():
                results[key] = _read_json(f)
        if not results:
            raise PctpError(f"{runs}: no finished cells to report on; run the sweep first")
    else:
        data = ensure_data(spec, spec_path, progress)
        for i, (key, cell) in enumerate(cells.items(), 1):
            state = "done" if (runs / key / "metrics.json").is_file() else "running"
            if progress:
                print(f"[{i}/{len(cells)}] {key}: {state}", flush=True)
            try:
                results[key] = run_cell(spec, cell, runs / key, data, progress)
            except PctpError as e:  # e.g. a loss that turned NaN: keep going, report it, retry on rerun
                failed[key] = str(e)
                print(f"[{i}/{len(cells)}] {key}: failed: {e}", flush=True)
    # The report is written whatever failed: it lists the failed cells and what they left uncomputed.
    write_report(spec, spec_path, items, results, out, failed)
    if progress:
        print(f"report: {out / 'report.md'} ({len(results)}/{len(cells)} cells)")
    if failed:
        first = next(iter(failed))
        raise PctpError(
            f"{spec_path}: {len(failed)} of {len(cells)} cells failed (first: {first}: {failed[first]}); "
            "rerun the same command to retry them"
        )
    return out
