"""A finished sweep cell's ``metrics.json`` as a type: its scores (``MetricsRecord``, the type
``pctp-sumo eval`` writes too), what it cost, and its learning curve. Written by the sweep when a
cell is done (its presence marks the cell done) and read back by the report."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.run_eval import json_ready
from pctp_sumo.fileio import atomic_write
from pctp_sumo.metrics.record import MetricsRecord


@dataclass(frozen=True)
class CellResult:
    """``cell``: the cell's settings (``Cell``'s fields); ``metrics``: focal agents, or every scored
    agent with the spec's ``all_scored``; ``scored_rows``: agents in ``rows.parquet``;
    ``train_seconds``/``eval_seconds``: wall time; ``steps``: optimizer steps trained;
    ``val_curve``: per evaluated epoch, ``step`` and the ``val_*`` metrics of ``log.csv``;
    ``step_diagnostics``: the scored rows' per-step (0.1 s) errors (``run_eval.step_diagnostics``;
    None in cells written before it was kept);
    ``cooldown_seconds``: of a budget cell (a WSD cool-down branch), the branch's own training time
    (``train_seconds`` also counts its trunk up to the branch point); 0 otherwise."""

    key: str
    cell: dict[str, Any]
    metrics: MetricsRecord
    scored_rows: int
    train_seconds: float
    eval_seconds: float
    steps: int
    val_curve: tuple[dict[str, float], ...] = ()
    step_diagnostics: dict[str, Any] | None = None
    cooldown_seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "cell": self.cell,
            **self.metrics.to_json(),
            "scored_rows": self.scored_rows,
            "train_seconds": self.train_seconds,
            "eval_seconds": self.eval_seconds,
            "steps": self.steps,
            "val_curve": list(self.val_curve),
            **({} if self.step_diagnostics is None else {"step_diagnostics": self.step_diagnostics}),
            **({"cooldown_seconds": self.cooldown_seconds} if self.cooldown_seconds else {}),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], source: str) -> CellResult:
        metrics = MetricsRecord.from_json(data, source)
        try:
            return cls(
                key=str(data["key"]),
                cell=dict(data.get("cell") or {}),
                metrics=metrics,
                scored_rows=int(data.get("scored_rows", metrics.rows)),
                train_seconds=float(data.get("train_seconds") or 0.0),
                eval_seconds=float(data.get("eval_seconds") or 0.0),
                steps=int(data.get("steps", 0)),
                val_curve=tuple(
                    {str(k): float(v) for k, v in p.items() if v is not None}
                    for p in data.get("val_curve") or ()
                ),
                step_diagnostics=data.get("step_diagnostics"),
                cooldown_seconds=float(data.get("cooldown_seconds") or 0.0),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise PctpError(f"{source}: not a sweep cell's metrics.json ({type(e).__name__}: {e})") from None


def write_cell_result(path: Path, result: CellResult) -> None:
    atomic_write(path, json.dumps(json_ready(result.to_json()), indent=2))


def read_cell_json(path: Path) -> dict[str, Any]:
    """A cell's own JSON file; a damaged one is an error naming it (deleting the file redoes it)."""
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PctpError(f"{path}: unreadable ({type(e).__name__}); delete it to redo that cell") from None
    if not isinstance(data, dict):
        raise PctpError(f"{path}: not a JSON object; delete it to redo that cell")
    return data


def read_cell_result(path: Path) -> CellResult:
    """A cell's metrics.json; a damaged one is an error naming it (deleting the file redoes the cell)."""
    data = read_cell_json(path)
    try:
        return CellResult.from_json(data, str(path))
    except PctpError as e:
        raise PctpError(f"{e}; delete it to redo that cell") from None
