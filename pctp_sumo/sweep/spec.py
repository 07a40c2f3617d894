"""A sweep spec (``eval/NAME.toml``) as types, and the grid of cells it plans.

Read by the sweep (which runs the cells) and by the report (which lays them out); neither imports the
other. Horizons are given in seconds and turned into steps at the AV2 rate of 10 Hz.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Final, Literal

from pctp_sumo.config import check_seed, check_workers, load_dataclass, read_toml
from pctp_sumo.constants import MAX_SCENARIOS, STEP_HZ
from pctp_sumo.errors import PctpError
from pctp_sumo.model.config import Method, ModelConfig
from pctp_sumo.model.pivots import pivot_layout, scale_schedule
from pctp_sumo.overrides import Override, apply_override
from pctp_sumo.resources import SPEC, resolve

Family = Literal["methods", "schedules", "ablations"]


@dataclass(frozen=True)
class Ablation:
    """A named set of PCTP's Table-4 switches (PP: pivot prediction, MSP: multi-scale pivots, PTP:
    pivot-guided trajectory), and optionally other ``[model]`` settings that make a PCTP variant
    (e.g. the reference code's decoder: ``model = {trajectory_query = "reference", ...}``)."""

    name: str
    use_pp: bool = True
    use_msp: bool = True
    use_ptp: bool = True
    model: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DataSpec:
    """The dataset every cell trains and evaluates on; generated from ``recipe`` if it is missing."""

    path: str
    recipe: str | None = None  # datasets/NAME.toml, used only when ``path`` has no manifest yet
    scenarios: int | None = None
    seed: int | None = None
    workers: int | None = None

    def __post_init__(self) -> None:
        if not self.path.strip():
            raise ValueError("data.path is empty")
        if self.seed is not None:
            check_seed("data.seed", self.seed)
        if self.workers is not None:
            check_workers("data.workers", self.workers, low=1)
        if self.scenarios is not None and not 1 <= self.scenarios <= MAX_SCENARIOS:
            raise ValueError(f"data.scenarios = {self.scenarios} is outside [1, {MAX_SCENARIOS}]")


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
    # the methods family's seeds at some horizons, keyed by the horizon in seconds ("6" = [0, 1, 2]);
    # the other horizons take ``seeds``
    horizon_seeds: dict[str, tuple[int, ...]] = field(default_factory=dict)
    # Training budgets in optimizer steps: each trained cell becomes one run with schedule = "wsd" and a
    # cool-down branch at each budget (train.cooldown_fraction of it long), scored as a cell per budget;
    # untrained methods (constant velocity) stay one cell. Empty: one cell per run, as [train] says.
    budgets: tuple[int, ...] = ()
    runs: str | None = None  # where the cells go (default $PCTP_SUMO_CACHE/sweeps/<spec name>; ~ expands)
    split: Literal["val", "test", "dev"] = "val"  # the scored split: dev for design choices, test once
    all_scored: bool = False  # score every scored agent, not only the focal one
    device: str = "auto"  # cpu, cuda[:N], or auto: cuda where available (`sweep --device` overrides)
    workers: int = 1  # cells trained side by side (processes); give each train.threads = 1
    model: dict[str, Any] = field(default_factory=dict)  # [model] overrides on top of the preset
    train: dict[str, Any] = field(default_factory=dict)  # [train] overrides on top of the preset
    # [method_train.NAME]: [train] overrides for one method's cells on top of [train] (e.g. each
    # decoder at its own tuned batch size and learning rate); PCTP's ablation and schedule cells too
    method_train: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.horizons_s or not self.methods or not self.seeds:
            raise ValueError("horizons_s, methods and seeds must each list at least one value")
        if "pctp" not in self.methods and (self.schedules or self.ablations):
            raise ValueError("schedules and ablations vary PCTP: add 'pctp' to methods")
        for key in ("method", "pivot_schedule", "use_pp", "use_msp", "use_ptp"):
            if key in self.model:
                raise ValueError(f"model.{key} is set by the grid, not in [model]")
        for key in ("horizon", "seed", *(("schedule", "cooldowns", "branch_step") if self.budgets else ())):
            if key in self.train:
                raise ValueError(f"train.{key} is set by the grid, not in [train]")
        for method, table in self.method_train.items():
            if method not in self.methods or method in UNTRAINED_METHODS:
                raise ValueError(f"method_train.{method}: not a trained method of methods")
            for key in (
                "horizon",
                "seed",
                *(("schedule", "cooldowns", "branch_step") if self.budgets else ()),
            ):
                if key in table:
                    raise ValueError(f"method_train.{method}.{key} is set by the grid, not in [method_train]")
        check_workers("workers", self.workers, low=1)
        for name in ("seeds", "schedule_seeds", "ablation_seeds"):
            for seed in getattr(self, name) or ():
                check_seed(name, seed)
        if self.budgets and (
            any(b < 1 for b in self.budgets) or list(self.budgets) != sorted(set(self.budgets))
        ):
            raise ValueError(f"budgets must be positive and strictly increasing, got {list(self.budgets)}")
        for a in self.ablations:
            for key in ("method", "pivot_schedule", "use_pp", "use_msp", "use_ptp"):
                if key in a.model:
                    raise ValueError(f"ablation {a.name!r}: model.{key} is set by the grid or the switches")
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
    variant: str = ""  # an ablation's name when it sets other [model] settings (part of the key)
    model: tuple[tuple[str, Any], ...] = ()  # those settings, sorted by name
    budget: int = 0  # optimizer steps to the cool-down branch this cell scores; 0: a run of its own

    @property
    def key(self) -> str:
        """The cell's folder name: the run's, and the budget for a cool-down branch."""
        return self.run_key + (f"-b{self.budget:06d}" if self.budget else "")

    @property
    def run_key(self) -> str:
        """The folder name of the training run (shared by a run's budget cells)."""
        name = f"h{self.horizon:03d}-{self.method}"
        if self.method == "pctp":
            name += "-s" + "_".join(map(str, self.schedule))
            name += "".join(
                f"-no{s}"
                for s, on in (("pp", self.use_pp), ("msp", self.use_msp), ("ptp", self.use_ptp))
                if not on
            )
            if self.variant:
                name += f"-{self.variant}"
        return f"{name}-seed{self.seed}"


@dataclass(frozen=True)
class PlanItem:
    """A cell as it appears in one family of the report, with that family's label."""

    family: Family
    label: str  # method name, schedule at the reference horizon ("[1, 2, 6]"), or ablation name
    cell: Cell


UNTRAINED_METHODS: Final = ("cv",)  # no weights: evaluated once, whatever the budget


def load_spec(path: str | Path, overrides: Sequence[Override] = ()) -> SweepSpec:
    """Read and check a sweep spec (a shipped spec's name or a path), then each ``--set`` override
    on top; bad methods, schedules, horizons or [model]/[train] settings raise PctpError naming the
    file or the override."""
    path = resolve(SPEC, path)
    data = read_toml(path)
    spec = _checked(data, str(path))
    for o in overrides:
        data = apply_override(data, o)
        spec = _checked(data, o.source)
    return spec


def _checked(data: dict[str, Any], source: str) -> SweepSpec:
    from pctp_sumo.training.config import resolve_config

    spec = load_dataclass(SweepSpec, data, source)
    for schedule in (spec.schedule, *spec.schedules):
        try:
            pivot_layout(spec.schedule_horizon, schedule)
        except PctpError as e:
            raise PctpError(f"{source}: schedule_horizon = {spec.schedule_horizon}: {e}") from None
    known = {f.name for f in fields(ModelConfig)}
    for a in spec.ablations:
        unknown = sorted(set(a.model) - known)
        if unknown:
            raise PctpError(f"{source}: ablation {a.name!r}: unknown [model] setting(s) {', '.join(unknown)}")
    for text, seeds in spec.horizon_seeds.items():
        try:
            known = float(text) in spec.horizons_s
        except ValueError:
            known = False
        if not known or not seeds:
            raise PctpError(f"{source}: horizon_seeds.{text}: not one of horizons_s, or no seeds listed")
    for name in ("horizons_s", "schedule_horizons_s", "ablation_horizons_s"):
        for s in getattr(spec, name) or ():
            if s <= 0 or abs(s * STEP_HZ - round(s * STEP_HZ)) > 1e-9:
                raise PctpError(f"{source}: {name}: {s} s is not a positive whole number of 0.1 s steps")
            if name != "horizons_s" and s not in spec.horizons_s:
                raise PctpError(f"{source}: {name}: {s} s is not one of horizons_s")
    # [model] and [train] as a training config (the message names the file or --set), then each cell's
    resolve_config({"preset": spec.preset, "model": spec.model, "train": spec.train}, source=source)
    check_cell_configs(spec, source)
    return spec


def check_cell_configs(spec: SweepSpec, path: str | Path) -> None:
    """Resolve every cell's training config (preset, [model], [train], the cell's settings) as its
    run will, so that an unknown key or an impossible value in the spec fails when it loads, before
    any data is generated or any cell trains."""
    from pctp_sumo.training.config import resolve_config

    seen: set[str] = set()
    for item in plan(spec):
        if item.cell.key in seen:
            continue
        seen.add(item.cell.key)
        try:
            resolve_config(cell_config(spec, item.cell), horizon=item.cell.horizon, seed=item.cell.seed)
        except PctpError as e:
            raise PctpError(f"{path}: cell {item.cell.key}: {str(e).replace('<config>: ', '')}") from None


def steps(seconds: float) -> int:
    return int(round(seconds * STEP_HZ))


def schedule_label(schedule: tuple[int, ...]) -> str:
    return "-".join(map(str, schedule))


def plan(spec: SweepSpec) -> list[PlanItem]:
    """Every (family, label, cell) of the grid, in report order."""

    def scaled(schedule: tuple[int, ...], horizon: int) -> tuple[int, ...]:
        return scale_schedule(schedule, spec.schedule_horizon, horizon, keep=spec.schedule_scaling)

    def cell(h: int, method: str, schedule: tuple[int, ...], seed: int, abl: Ablation | None = None) -> Cell:
        a = abl or Ablation("full")
        model = tuple(sorted(a.model.items()))
        variant = a.name if model else ""
        return Cell(h, method, scaled(schedule, h), a.use_pp, a.use_msp, a.use_ptp, seed, variant, model)

    def budgeted(items: list[PlanItem]) -> list[PlanItem]:
        """Each trained cell once per budget (budgets innermost: a run's cells are adjacent)."""
        if not spec.budgets:
            return items
        return [
            PlanItem(it.family, it.label, dataclasses.replace(it.cell, budget=b))
            for it in items
            for b in (() if it.cell.method in UNTRAINED_METHODS else spec.budgets) or (0,)
        ]

    items = []
    seeds_at = {float(k): v for k, v in spec.horizon_seeds.items()}
    for s in spec.horizons_s:
        for method in spec.methods:
            items += [
                PlanItem("methods", method, cell(steps(s), method, spec.schedule, n))
                for n in seeds_at.get(s, spec.seeds)
            ]
    for s in spec.schedule_horizons_s or spec.horizons_s:
        for schedule in spec.schedules:
            label = "[" + ", ".join(map(str, schedule)) + "]"
            seeds = spec.schedule_seeds or spec.seeds
            items += [PlanItem("schedules", label, cell(steps(s), "pctp", schedule, n)) for n in seeds]
    for s in spec.ablation_horizons_s or spec.horizons_s:
        for abl in (Ablation("full"), *spec.ablations) if spec.ablations else ():
            seeds = spec.ablation_seeds or spec.seeds
            items += [
                PlanItem("ablations", abl.name, cell(steps(s), "pctp", spec.schedule, n, abl)) for n in seeds
            ]
    return budgeted(items)


def cell_config(spec: SweepSpec, cell: Cell) -> dict[str, Any]:
    """The training config of a cell, in the form ``pctp_sumo.training.train`` accepts (a TOML's
    content: preset plus [model] and [train] overrides)."""
    model = {
        **spec.model,
        **dict(cell.model),
        "method": cell.method,
        "pivot_schedule": list(cell.schedule),
        "use_pp": cell.use_pp,
        "use_msp": cell.use_msp,
        "use_ptp": cell.use_ptp,
    }
    train = {**spec.train, **spec.method_train.get(cell.method, {})}
    if spec.budgets and cell.method not in UNTRAINED_METHODS:  # one run, a cool-down branch per budget
        train.update(schedule="wsd", cooldowns=list(spec.budgets))
    return {"preset": spec.preset, "model": model, "train": train}
