"""Sweeps: a spec's grid of cells trained and evaluated on one dataset, and the report folder.

Above ``pctp_sumo.evaluation``: a cell is one training run scored the way ``eval`` scores it.
``run_sweep`` is imported lazily, so that ``pctp-sumo --help`` does not pull in torch or matplotlib.
"""

from __future__ import annotations

from typing import Any

__all__ = ["run_sweep"]


def __getattr__(name: str) -> Any:
    if name == "run_sweep":
        from pctp_sumo.sweep.run import run_sweep

        return run_sweep
    raise AttributeError(f"module 'pctp_sumo.sweep' has no attribute {name!r}")
