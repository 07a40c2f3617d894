"""A report's own copy of what it was computed from, committed with it: every reported cell's
per-agent rows (``cell_rows.parquet``, zstd-compressed, the metrics as float32) and its
``metrics.json`` (``cells.json``), and the sweep's invocation log. ``pctp-sumo sweep SPEC
--report-only`` rebuilds the report from these where the cells' folders are absent (a fresh clone,
without the sweep cache), and from the cache where it has a cell; the paired sections are always
computed from the archived rows, so both give the same report.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pctp_sumo.constants import SWEEP_LOG_FILE
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.run_eval import json_ready
from pctp_sumo.fileio import atomic_path, atomic_write
from pctp_sumo.sweep.result import CellResult

ROWS_FILE: Final = "cell_rows.parquet"
CELLS_FILE: Final = "cells.json"
CELL_COLUMN: Final = "cell"  # the cell key of each archived row
FLOAT_TYPE: Final = np.float32  # metres to 0.1 mm at the study's errors (< 1 km): far below any CI


def _ready(df: pd.DataFrame, key: str) -> pd.DataFrame:
    out = df.drop(columns=["seed"], errors="ignore").copy()
    for c in out.columns:
        if pd.api.types.is_float_dtype(out[c]):
            out[c] = out[c].astype(FLOAT_TYPE)
    out.insert(0, CELL_COLUMN, key)
    return out


def write_rows(out: Path, rows: Mapping[str, pd.DataFrame]) -> Path:
    """``rows``: cell key → that cell's rows (as ``rows.parquet`` holds them), written as one file in
    key order."""
    frames = [_ready(rows[k], k) for k in sorted(rows)]
    table = pa.Table.from_pandas(pd.concat(frames, ignore_index=True), preserve_index=False)
    path = out / ROWS_FILE
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd", compression_level=9, use_dictionary=True)
    return path


def read_rows(out: Path) -> dict[str, pd.DataFrame]:
    """Cell key → its archived rows (empty without an archive); a broken file is a PctpError."""
    path = out / ROWS_FILE
    if not path.is_file():
        return {}
    try:
        df = pq.read_table(path).to_pandas()
    except Exception as e:  # noqa: BLE001 -- pyarrow raises several types for a broken file
        raise PctpError(f"{path}: not a readable rows archive: {e}") from None
    if CELL_COLUMN not in df.columns:
        raise PctpError(f"{path}: no {CELL_COLUMN!r} column; not a rows archive")
    return {
        str(k): g.drop(columns=[CELL_COLUMN]).reset_index(drop=True)
        for k, g in df.groupby(CELL_COLUMN, sort=True)
    }


def write_cells(out: Path, results: Mapping[str, CellResult], log: Path | None) -> None:
    """The cells' ``metrics.json`` contents (key order) and, if there is one, the invocation log."""
    # through from_json once, as a fresh clone reads them back, so that both write the same bytes
    data = {k: CellResult.from_json(json_ready(results[k].to_json()), k).to_json() for k in sorted(results)}
    atomic_write(out / CELLS_FILE, json.dumps(json_ready(data), indent=1))
    if log is not None and log.is_file():
        atomic_write(out / SWEEP_LOG_FILE, log.read_text())


def read_cells(out: Path) -> dict[str, CellResult]:
    """Cell key → its archived ``metrics.json`` (empty without an archive)."""
    path = out / CELLS_FILE
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PctpError(f"{path}: unreadable ({type(e).__name__})") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise PctpError(f"{path}: not a JSON object of cells")
    return {str(k): CellResult.from_json(v, f"{path} [{k}]") for k, v in data.items()}
