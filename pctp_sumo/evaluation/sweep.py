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
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pctp_sumo.config import load_dataclass, read_toml
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.horizons import breakdown_table, metric_columns
from pctp_sumo.evaluation.metrics import STEP_HZ
from pctp_sumo.evaluation.run_eval import focal_behaviours, json_ready, nested_metrics, object_type_names
from pctp_sumo.model.config import Method
from pctp_sumo.model.pivots import pivot_layout, scale_schedule

Family = Literal["methods", "schedules", "ablations"]


@dataclass(frozen=True)
class Ablation:
    """A named set of PCTP's Table-4 switches (PP: pivot prediction, MSP: multi-scale pivots, PTP:
    pivot-guided trajectory)."""

    name: str
    use_pp: bool = True
    use_msp: bool = True
    use_ptp: bool = True


@dataclass(frozen=True)
class DataSpec:
    """The dataset every cell trains and evaluates on; generated from ``recipe`` if it is missing."""

    path: str
    recipe: str | None = None  # datasets/NAME.toml, used only when ``path`` has no manifest yet
    scenarios: int | None = None
    seed: int | None = None
    workers: int | None = None


@dataclass(frozen=True)
class SweepSpec:
    """One sweep. Horizons are in seconds (10 steps each); schedules are pivot counts per level,
    coarse to fine, at ``schedule_horizon`` steps."""

    data: DataSpec
    title: str = "Horizon sweep"
    preset: str = "small"
    horizons_s: tuple[float, ...] = (3.0, 6.0, 9.0, 12.0)
    methods: tuple[Method, ...] = ("pctp", "qcnet", "endpoint", "mlp", "cv")
    schedule: tuple[int, ...] = (1, 2, 6)
    schedules: tuple[tuple[int, ...], ...] = ()
    schedule_horizon: int = 60
    schedule_scaling: Literal["interval", "count"] = "count"  # same levels at every horizon
    schedule_horizons_s: tuple[float, ...] | None = None  # default: every horizon
    schedule_seeds: tuple[int, ...] | None = None  # default: seeds
    ablations: tuple[Ablation, ...] = ()
    ablation_horizons_s: tuple[float, ...] | None = None  # default: every horizon
    ablation_seeds: tuple[int, ...] | None = None  # default: seeds
    seeds: tuple[int, ...] = (0,)
    runs: str | None = None  # where the cells' runs go (default runs/sweeps/<spec name>)
    split: Literal["val", "test"] = "val"
    all_scored: bool = False  # score every scored agent, not only the focal one
    device: str = "cpu"
    model: dict[str, Any] = field(default_factory=dict)  # [model] overrides on top of the preset
    train: dict[str, Any] = field(default_factory=dict)  # [train] overrides on top of the preset

    def __post_init__(self) -> None:
        if not self.horizons_s or not self.methods or not self.seeds:
            raise ValueError("horizons_s, methods and seeds must each list at least one value")
        if "pctp" not in self.methods and (self.schedules or self.ablations):
            raise ValueError("schedules and ablations vary PCTP: add 'pctp' to methods")
        for key in ("method", "pivot_schedule", "use_pp", "use_msp", "use_ptp"):
            if key in self.model:
                raise ValueError(f"model.{key} is set by the grid, not in [model]")
        for key in ("horizon", "seed"):
            if key in self.train:
                raise ValueError(f"train.{key} is set by the grid, not in [train]")
        names = [a.name for a in self.ablations]
        if len(set(names)) != len(names) or "full" in names:
            raise ValueError("ablation names must be unique and not 'full'")


@dataclass(frozen=True)
class Cell:
    """One training run: a model configuration at one horizon (steps) and one seed."""

    horizon: int
    method: str
    schedule: tuple[int, ...]
    use_pp: bool
    use_msp: bool
    use_ptp: bool
    seed: int

    @property
    def key(self) -> str:
        name = f"h{self.horizon:03d}-{self.method}"
        if self.method == "pctp":
            name += "-s" + "_".join(map(str, self.schedule))
            name += "".join(
                f"-no{s}"
                for s, on in (("pp", self.use_pp), ("msp", self.use_msp), ("ptp", self.use_ptp))
                if not on
            )
        return f"{name}-seed{self.seed}"


@dataclass(frozen=True)
class PlanItem:
    """A cell as it appears in one family of the report, with that family's label."""

    family: Family
    label: str  # method name, schedule at the reference horizon ("[1, 2, 6]"), or ablation name
    cell: Cell


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec; bad methods, schedules or horizons raise PctpError naming it."""
    path = Path(path)
    spec = load_dataclass(SweepSpec, read_toml(path), str(path))
    for schedule in (spec.schedule, *spec.schedules):
        try:
            pivot_layout(spec.schedule_horizon, schedule)
        except PctpError as e:
            raise PctpError(f"{path}: schedule_horizon = {spec.schedule_horizon}: {e}") from None
    for name in ("horizons_s", "schedule_horizons_s", "ablation_horizons_s"):
        for s in getattr(spec, name) or ():
            if s <= 0 or abs(s * STEP_HZ - round(s * STEP_HZ)) > 1e-9:
                raise PctpError(f"{path}: {name}: {s} s is not a positive whole number of 0.1 s steps")
            if name != "horizons_s" and s not in spec.horizons_s:
                raise PctpError(f"{path}: {name}: {s} s is not one of horizons_s")
    return spec


def _steps(seconds: float) -> int:
    return int(round(seconds * STEP_HZ))


def schedule_label(schedule: tuple[int, ...]) -> str:
    return "-".join(map(str, schedule))


def plan(spec: SweepSpec) -> list[PlanItem]:
    """Every (family, label, cell) of the grid, in report order."""

    def scaled(schedule: tuple[int, ...], horizon: int) -> tuple[int, ...]:
        return scale_schedule(schedule, spec.schedule_horizon, horizon, keep=spec.schedule_scaling)

    def cell(h: int, method: str, schedule: tuple[int, ...], seed: int, abl: Ablation | None = None) -> Cell:
        a = abl or Ablation("full")
        return Cell(h, method, scaled(schedule, h), a.use_pp, a.use_msp, a.use_ptp, seed)

    items = []
    for s in spec.horizons_s:
        for method in spec.methods:
            items += [
                PlanItem("methods", method, cell(_steps(s), method, spec.schedule, n)) for n in spec.seeds
            ]
    for s in spec.schedule_horizons_s or spec.horizons_s:
        for schedule in spec.schedules:
            label = "[" + ", ".join(map(str, schedule)) + "]"
            seeds = spec.schedule_seeds or spec.seeds
            items += [PlanItem("schedules", label, cell(_steps(s), "pctp", schedule, n)) for n in seeds]
    for s in spec.ablation_horizons_s or spec.horizons_s:
        for abl in (Ablation("full"), *spec.ablations) if spec.ablations else ():
            seeds = spec.ablation_seeds or spec.seeds
            items += [
                PlanItem("ablations", abl.name, cell(_steps(s), "pctp", spec.schedule, n, abl)) for n in seeds
            ]
    return items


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
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def _recorded_future(data: Path, split: str) -> int:
    from pctp_sumo.data.reader import list_scenarios, read_scenario

    first = list_scenarios(data, split)[0]
    sc = read_scenario(first.parquet)
    return sc.num_timestamps - sc.num_observed


def ensure_data(spec: SweepSpec, spec_path: Path, progress: bool) -> Path:
    """The dataset folder, generated from the recipe when it has no manifest yet (resumable)."""
    data = Path(spec.data.path)
    if not (data / "manifest.parquet").is_file():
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
    longest = max(_steps(s) for s in spec.horizons_s)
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
        old = json.loads(path.read_text())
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
        return json.loads(done.read_text())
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
    groups = {"object_type": object_type_names(preds.object_types)}
    behaviours = focal_behaviours(data, preds.scenario_ids)
    if behaviours is not None:
        groups = {"behaviour": behaviours, **groups}
    table = breakdown_table(preds.loc, preds.prob, preds.target, preds.target_valid, groups)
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
                results[key] = json.loads(f.read_text())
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
    if results:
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
