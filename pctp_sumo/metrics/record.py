"""The scores of a ``metrics.json``: one type, written by ``pctp-sumo eval`` and by every sweep cell,
and read back by the sweep's report and the comparison scripts.

Horizons are keyed in seconds: ``by_horizon_s["6"]`` holds the metrics of the first 6 s of the
future (a horizon cut, the best mode re-selected at the cut); the full horizon is ``horizon_steps``
0.1 s steps. Group breakdowns (``by_behaviour``, ``by_object_type``) are at the full horizon.
Metric names are those of ``pctp_sumo.metrics.metric_columns`` (``minFDE_6``, ``brier_minFDE_6``…),
distances in metres, miss rates as shares; a value that could not be computed is None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.errors import PctpError

Scores = dict[str, float | None]


def seconds_key(steps: int) -> str:
    """The ``by_horizon_s`` key of a cut of ``steps`` 0.1 s steps: "6" for 60, "0.5" for 5."""
    return f"{steps / STEP_HZ:g}"


@dataclass(frozen=True)
class MetricsRecord:
    """Scores of one set of predictions. ``horizon_steps``: the full horizon (0.1 s steps);
    ``rows``: agents scored; ``by_horizon_s``: seconds key → scores of that cut."""

    horizon_steps: int
    rows: int
    by_horizon_s: dict[str, Scores]
    by_behaviour: dict[str, Scores] = field(default_factory=dict)
    by_object_type: dict[str, Scores] = field(default_factory=dict)

    @property
    def metrics(self) -> Scores:
        """The scores at the full horizon."""
        return self.by_horizon_s[seconds_key(self.horizon_steps)]

    def at_seconds(self, seconds: float) -> Scores:
        return self.by_horizon_s[f"{seconds:g}"]

    def by_cut_steps(self) -> dict[int, Scores]:
        """The cuts keyed in 0.1 s steps, in order."""
        return {round(float(k) * STEP_HZ): v for k, v in self.by_horizon_s.items()}

    @classmethod
    def from_table(cls, table: pd.DataFrame, rows: int) -> MetricsRecord:
        """From ``pctp_sumo.metrics.score_predictions``'s long table (breakdown, group, horizon_steps,
        horizon_s, count, one column per metric) of ``rows`` scored agents."""
        cols = [c for c in table.columns if c not in ("breakdown", "group", "horizon_steps", "horizon_s")]
        full = int(table["horizon_steps"].max())
        overall = table[table["breakdown"] == "all"].sort_values("horizon_steps")

        def scores(r: Any) -> Scores:
            return {c: _number(getattr(r, c)) for c in cols}

        groups: dict[str, dict[str, Scores]] = {}
        for name in dict.fromkeys(table["breakdown"]):
            if name != "all":
                sub = table[(table["breakdown"] == name) & (table["horizon_steps"] == full)]
                groups[name] = {str(r.group): scores(r) for r in sub.itertuples()}
        return cls(
            horizon_steps=full,
            rows=rows,
            by_horizon_s={seconds_key(int(r.horizon_steps)): scores(r) for r in overall.itertuples()},
            by_behaviour=groups.get("behaviour", {}),
            by_object_type=groups.get("object_type", {}),
        )

    def to_json(self) -> dict[str, Any]:
        """The record's keys of a metrics.json (``metrics`` repeats the full horizon's scores)."""
        return {
            "horizon_steps": self.horizon_steps,
            "rows": self.rows,
            "metrics": self.metrics,
            "by_horizon_s": self.by_horizon_s,
            "by_behaviour": self.by_behaviour,
            "by_object_type": self.by_object_type,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], source: str) -> MetricsRecord:
        """Read the record's keys of a metrics.json; other keys are left to the caller. A sweep cell
        written before horizons were keyed in seconds (``by_cut``, keyed in steps) reads the same."""
        try:
            if "by_horizon_s" in data:
                by_s = {str(k): _scores(v) for k, v in data["by_horizon_s"].items()}
            else:
                by_s = {seconds_key(int(k)): _scores(v) for k, v in data["by_cut"].items()}
            steps = int(data.get("horizon_steps") or max(round(float(k) * STEP_HZ) for k in by_s))
            record = cls(
                horizon_steps=steps,
                rows=int(data.get("rows", 0)),
                by_horizon_s=by_s,
                by_behaviour={str(k): _scores(v) for k, v in (data.get("by_behaviour") or {}).items()},
                by_object_type={str(k): _scores(v) for k, v in (data.get("by_object_type") or {}).items()},
            )
            record.metrics  # noqa: B018 -- the full horizon must be among the cuts
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise PctpError(f"{source}: not a metrics.json ({type(e).__name__}: {e})") from None
        return record


def _number(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _scores(d: Any) -> Scores:
    if not isinstance(d, dict):
        raise TypeError(f"expected metric name → value, got {type(d).__name__}")
    return {str(k): None if v is None else float(v) for k, v in d.items()}
