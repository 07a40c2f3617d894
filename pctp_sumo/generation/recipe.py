"""Dataset recipes (``datasets/*.toml``): which networks, what demand, how scenarios are cut, how many.

A recipe is a frozen dataclass loaded strictly (unknown keys are errors). The embedded default
(``pctp_sumo/recipes/default.toml``) is used when no recipe is given.

A split may cut its runs its own way (``[splits.<name>]``: window stride, focal agents per window,
scenarios per run), so that the evaluation splits are made of many short runs with non-overlapping
windows while ``train`` keeps overlapping ones. A split with its own settings draws its runs from its
own seed stream (``stream``), so it shares no simulation run with the same split of a recipe that cuts
it the recipe-wide way. Scenario ids hash the recipe-wide settings (everything but ``splits`` and the
dev count) plus the split's own settings if any: adding or changing an evaluation split leaves the
train split's bytes as they were.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Final

import orjson

from pctp_sumo.config import check_seed, load_dataclass, read_toml, to_dict
from pctp_sumo.constants import MAX_RUN_SIMULATED_S, MAX_SCENARIOS, SPLITS
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.windows import WindowRecipe
from pctp_sumo.sim.demand import DemandRecipe
from pctp_sumo.sim.shipped import ShippedRoutes

EVAL_SPLITS: Final = ("val", "test", "dev")  # the splits that are scored, never trained on


@dataclass(frozen=True)
class SplitCounts:
    """Scenarios per split (``dev``: the split for design choices; 0 = none)."""

    train: int = 400
    val: int = 50
    test: int = 50
    dev: int = 0

    def __post_init__(self) -> None:
        if min(self.train, self.val, self.test, self.dev) < 0 or self.total == 0:
            raise ValueError("scenarios: counts must be >= 0 and not all zero")
        if self.total > MAX_SCENARIOS:
            raise ValueError(f"scenarios: {self.total} in all is beyond the limit of {MAX_SCENARIOS}")

    @property
    def total(self) -> int:
        return self.train + self.val + self.test + self.dev

    def scaled(self, total: int) -> SplitCounts:
        """The same proportions with ``total`` scenarios in all (each non-zero evaluation split gets at
        least 1)."""
        if total < 1:
            raise PctpError(f"--scenarios must be >= 1, got {total}")
        if total > MAX_SCENARIOS:
            raise PctpError(f"--scenarios {total} is beyond the limit of {MAX_SCENARIOS}")
        ev = {s: round(total * getattr(self, s) / self.total) if getattr(self, s) else 0 for s in EVAL_SPLITS}
        if total >= 1 + sum(1 for s in EVAL_SPLITS if getattr(self, s)):
            ev = {s: max(n, 1 if getattr(self, s) else 0) for s, n in ev.items()}
        train = max(total - sum(ev.values()), 0)
        test = max(total - train - ev["val"] - ev["dev"], 0)  # test absorbs any rounding excess
        return SplitCounts(train, ev["val"], test, ev["dev"])


@dataclass(frozen=True)
class SplitSettings:
    """How one split's runs are cut where it departs from the recipe: window ``stride`` (steps; at
    least history + future makes the windows non-overlapping), ``focal_per_window`` and
    ``scenarios_per_run`` (None: the recipe's), and the seed ``stream`` its run seeds are drawn from
    (0 is the recipe-wide stream)."""

    stride: int | None = None
    focal_per_window: int | None = None
    scenarios_per_run: int | None = None
    stream: int = 1

    def __post_init__(self) -> None:
        if self.scenarios_per_run is not None and self.scenarios_per_run < 1:
            raise ValueError("splits: scenarios_per_run must be >= 1")
        if self.stream < 0:
            raise ValueError("splits: stream must be >= 0")


@dataclass(frozen=True)
class DatasetRecipe:
    """Everything that determines a dataset's bytes (with the SUMO version).

    ``networks`` are names in ``networks/`` or paths to ``.toml``/``.net.xml``/``.osm`` files (relative
    to the recipe); runs cycle through them. ``network_demand`` replaces ``demand`` for the named
    networks; ``shipped_routes`` says, per network name, how a network's own calibrated routes
    (RESCO's) are used (unlisted networks use them at scale 1). Each run simulates ``warmup_s``
    seconds, then records ``record_margin`` × the minimum time that its quota of scenarios needs
    (some windows yield fewer focal agents), and goes on recording while it cannot yet cut its
    quota, up to ``record_limit`` × that minimum.
    """

    name: str
    networks: list[str]
    seed: int = 0
    scenarios: SplitCounts = field(default_factory=SplitCounts)
    scenarios_per_run: int = 100
    warmup_s: float = 60.0
    record_margin: float = 1.2
    record_limit: float = 4.0
    demand: DemandRecipe = field(default_factory=DemandRecipe)
    network_demand: dict[str, DemandRecipe] = field(default_factory=dict)
    shipped_routes: dict[str, ShippedRoutes] = field(default_factory=dict)
    window: WindowRecipe = field(default_factory=WindowRecipe)
    splits: dict[str, SplitSettings] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.networks:
            raise ValueError("networks: at least one network is required")
        check_seed("seed", self.seed)
        unknown = sorted(set(self.splits) - set(SPLITS))
        if unknown:
            raise ValueError(f"splits: unknown split(s) {', '.join(unknown)} (known: {', '.join(SPLITS)})")
        for split in self.splits:
            self.window_for(split)  # a bad stride or focal count fails here, naming the window
        if (
            self.scenarios_per_run < 1
            or self.warmup_s < 0
            or not 1 <= self.record_margin <= self.record_limit
        ):
            raise ValueError(
                "scenarios_per_run >= 1, warmup_s >= 0 and 1 <= record_margin <= record_limit required"
            )
        longest = self.warmup_s + max(
            self.record_s_for(self.scenarios_per_run_for(sp), sp) for sp in SPLITS
        ) * (self.record_limit / self.record_margin)
        if longest > MAX_RUN_SIMULATED_S:
            raise ValueError(
                f"a run could simulate up to {longest:.3g} s (warmup_s + the recording that "
                f"scenarios_per_run, window and record_limit imply), more than the limit of "
                f"{MAX_RUN_SIMULATED_S:g} s; lower them"
            )

    @property
    def record_s(self) -> float:
        return self.record_s_for(self.scenarios_per_run)

    def window_for(self, split: str) -> WindowRecipe:
        """The window recipe of ``split``: the recipe's, with the split's own stride and focal count."""
        own = self.splits.get(split)
        if own is None:
            return self.window
        changes: dict[str, Any] = {}
        if own.stride is not None:
            changes["stride"] = own.stride
        if own.focal_per_window is not None:
            changes["focal_per_window"] = own.focal_per_window
        try:
            return replace(self.window, **changes)
        except ValueError as e:
            raise ValueError(f"splits.{split}: {e}") from None

    def scenarios_per_run_for(self, split: str) -> int:
        own = self.splits.get(split)
        return own.scenarios_per_run if own and own.scenarios_per_run else self.scenarios_per_run

    def stream_for(self, split: str) -> int:
        """The seed stream of ``split``'s runs (0 unless the split has its own settings)."""
        own = self.splits.get(split)
        return own.stream if own else 0

    def record_s_for(self, quota: int, split: str = "train") -> float:
        """Seconds a run of ``split`` with ``quota`` scenarios records first: ``record_margin`` × the
        minimum its windows need. Sized by the run's own quota, not ``scenarios_per_run``, so the
        shorter runs that split a count evenly do not simulate time they never cut."""
        w = self.window_for(split)
        windows = math.ceil(max(quota, 1) / w.focal_per_window)
        steps = w.steps + (windows - 1) * w.stride
        return math.ceil(steps * self.record_margin) / 10.0

    def demand_for(self, network: str) -> DemandRecipe:
        return self.network_demand.get(network, self.demand)

    def shipped_for(self, network: str) -> ShippedRoutes:
        return self.shipped_routes.get(network, ShippedRoutes())

    def digest(self, counts: bool = True) -> str:
        """A short content hash of the whole recipe (the dataset folder's marker); settings added
        after the first datasets (``LATER_SETTINGS``) count only where they are set, so a recipe
        that leaves them empty hashes as it did before they existed. ``counts=False``: the hash
        without the scenario counts (the same recipe grown or shrunk)."""
        data = to_dict(self)
        if not data["scenarios"]["dev"]:
            del data["scenarios"]["dev"]
        if not counts:
            del data["scenarios"]
        return _hash(_without_empty_later(data))

    def split_digest(self, split: str) -> str:
        """The hash in ``split``'s scenario ids: the recipe-wide settings (without ``splits`` and the
        dev count, which do not change the other splits' runs), plus the split's own settings. For a
        recipe without either it equals ``digest()``."""
        wide = to_dict(self)
        del wide["splits"]
        del wide["scenarios"]["dev"]
        wide = _without_empty_later(wide)
        own = self.splits.get(split)
        return _hash(wide if own is None else {**wide, "split": split, "own": to_dict(own)})


# Recipe settings added after datasets existed: left out of the hashes while empty, so that adding
# them changed no dataset's ids or bytes.
LATER_SETTINGS: Final = ("splits", "shipped_routes")


def _without_empty_later(data: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in data.items() if not (k in LATER_SETTINGS and not v)}


def _hash(data: Any) -> str:
    return hashlib.sha256(orjson.dumps(data, option=orjson.OPT_SORT_KEYS)).hexdigest()[:16]


def embedded_recipes() -> list[str]:
    """Names of the recipes shipped in the package (``pctp_sumo/recipes/NAME.toml``)."""
    folder = resources.files("pctp_sumo.recipes")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_recipe(path: str | Path | None) -> tuple[DatasetRecipe, Path | None]:
    """The recipe at ``path`` (or the embedded default) and the folder its relative paths start from.

    A bare name that is no file (``cities``, ``default``) names an embedded recipe.
    """
    name = "default" if path is None else str(path)
    if path is None or (not Path(path).exists() and name in embedded_recipes()):
        import tomllib

        text = resources.files("pctp_sumo.recipes").joinpath(f"{name}.toml").read_text()
        return load_dataclass(DatasetRecipe, tomllib.loads(text), f"<embedded {name} recipe>"), None
    path = Path(path)
    if not path.exists() and path.suffix != ".toml":
        raise PctpError(
            f"recipe {name!r} not found: neither a file nor one of {', '.join(embedded_recipes())}"
        )
    return load_dataclass(DatasetRecipe, read_toml(path), str(path)), path.parent


def with_overrides(recipe: DatasetRecipe, scenarios: int | None, seed: int | None) -> DatasetRecipe:
    if scenarios is not None:
        recipe = replace(recipe, scenarios=recipe.scenarios.scaled(scenarios))
    if seed is not None:
        try:
            recipe = replace(recipe, seed=seed)
        except ValueError as e:
            raise PctpError(f"--seed: {e}") from None
    return recipe
