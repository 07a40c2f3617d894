"""Evaluation: AV2 metrics, horizon cuts and breakdowns, submissions, sweeps, reports and pictures.

The stage functions are imported lazily, so that ``pctp_sumo.evaluation.metrics`` (used by the
trainer every epoch) does not pull in matplotlib or the model code.
"""

from __future__ import annotations

from typing import Any

__all__ = ["evaluate_run", "run_sweep", "visualize"]

_LAZY = {
    "evaluate_run": "pctp_sumo.evaluation.run_eval",
    "run_sweep": "pctp_sumo.evaluation.sweep",
    "visualize": "pctp_sumo.evaluation.viz",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pctp_sumo.evaluation' has no attribute {name!r}")
