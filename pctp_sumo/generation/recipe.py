"""Dataset recipes (``datasets/*.toml``): which networks, what demand, how scenarios are cut, how many.

A recipe is a frozen dataclass loaded strictly (unknown keys are errors). The embedded default
(``pctp_sumo/recipes/default.toml``) is used when no recipe is given.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import orjson

from pctp_sumo.config import load_dataclass, read_toml, to_dict
from pctp_sumo.constants import MAX_RUN_SIMULATED_S
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.windows import WindowRecipe
from pctp_sumo.sim.demand import DemandRecipe
from pctp_sumo.sim.shipped import ShippedRoutes


@dataclass(frozen=True)
class SplitCounts:
    """Scenarios per split."""

    train: int = 400
    val: int = 50
    test: int = 50

    def __post_init__(self) -> None:
        if min(self.train, self.val, self.test) < 0 or self.total == 0:
            raise ValueError("scenarios: counts must be >= 0 and not all zero")

    @property
    def total(self) -> int:
        return self.train + self.val + self.test

    def scaled(self, total: int) -> SplitCounts:
        """The same proportions with ``total`` scenarios in all (val/test get at least 1 if non-zero)."""
        if total < 1:
            raise PctpError(f"--scenarios must be >= 1, got {total}")
        val = round(total * self.val / self.total) if self.val else 0
        test = round(total * self.test / self.total) if self.test else 0
        if total >= 3:
            val, test = max(val, 1 if self.val else 0), max(test, 1 if self.test else 0)
        train = max(total - val - test, 0)
        return SplitCounts(train, val, total - train - val)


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

    def __post_init__(self) -> None:
        if not self.networks:
            raise ValueError("networks: at least one network is required")
        if (
            self.scenarios_per_run < 1
            or self.warmup_s < 0
            or not 1 <= self.record_margin <= self.record_limit
        ):
            raise ValueError(
                "scenarios_per_run >= 1, warmup_s >= 0 and 1 <= record_margin <= record_limit required"
            )
        longest = self.warmup_s + self.record_s * self.record_limit / self.record_margin
        if longest > MAX_RUN_SIMULATED_S:
            raise ValueError(
                f"a run could simulate up to {longest:.3g} s (warmup_s + the recording that "
                f"scenarios_per_run, window and record_limit imply), more than the limit of "
                f"{MAX_RUN_SIMULATED_S:g} s; lower them"
            )

    @property
    def record_s(self) -> float:
        return self.record_s_for(self.scenarios_per_run)

    def record_s_for(self, quota: int) -> float:
        """Seconds a run with ``quota`` scenarios records first: ``record_margin`` × the minimum its
        windows need. Sized by the run's own quota, not ``scenarios_per_run``, so the shorter runs
        that split a count evenly do not simulate time they never cut."""
        windows = math.ceil(max(quota, 1) / self.window.focal_per_window)
        steps = self.window.steps + (windows - 1) * self.window.stride
        return math.ceil(steps * self.record_margin) / 10.0

    def demand_for(self, network: str) -> DemandRecipe:
        return self.network_demand.get(network, self.demand)

    def shipped_for(self, network: str) -> ShippedRoutes:
        return self.shipped_routes.get(network, ShippedRoutes())

    def digest(self) -> str:
        """A short content hash: part of every scenario id, so two recipes never share ids."""
        return hashlib.sha256(orjson.dumps(to_dict(self), option=orjson.OPT_SORT_KEYS)).hexdigest()[:16]


def load_recipe(path: str | Path | None) -> tuple[DatasetRecipe, Path | None]:
    """The recipe at ``path`` (or the embedded default) and the folder its relative paths start from."""
    if path is None:
        text = resources.files("pctp_sumo.recipes").joinpath("default.toml").read_text()
        import tomllib

        return load_dataclass(DatasetRecipe, tomllib.loads(text), "<embedded default recipe>"), None
    path = Path(path)
    return load_dataclass(DatasetRecipe, read_toml(path), str(path)), path.parent


def with_overrides(recipe: DatasetRecipe, scenarios: int | None, seed: int | None) -> DatasetRecipe:
    if scenarios is not None:
        recipe = replace(recipe, scenarios=recipe.scenarios.scaled(scenarios))
    if seed is not None:
        recipe = replace(recipe, seed=seed)
    return recipe
