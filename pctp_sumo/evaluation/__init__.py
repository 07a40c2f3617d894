"""Evaluation: ``eval`` (scores, tables, AV2 submissions) and pictures of scenarios and predictions.

The metrics themselves live below training, in ``pctp_sumo.metrics``. The stage functions are
imported lazily, so that ``pctp-sumo --help`` does not pull in torch or matplotlib.
"""

from __future__ import annotations

from typing import Any

__all__ = ["evaluate_run", "visualize"]

_LAZY = {
    "evaluate_run": "pctp_sumo.evaluation.run_eval",
    "visualize": "pctp_sumo.evaluation.viz",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pctp_sumo.evaluation' has no attribute {name!r}")
