"""Reading a dataset's ``manifest.parquet`` (one row per scenario; written by
``pctp_sumo.scenarios.manifest``). Every stage that reads the manifest reads it here.

Real AV2 data has no manifest: ``read_manifest`` then returns None and callers fall back to what the
scenario files themselves hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from pctp_sumo.constants import MANIFEST_FILE
from pctp_sumo.errors import PctpError


def manifest_path(data: str | Path) -> Path:
    return Path(data) / MANIFEST_FILE


def has_manifest(data: str | Path) -> bool:
    return manifest_path(data).is_file()


def read_manifest(data: str | Path, columns: Sequence[str] | None = None) -> pd.DataFrame | None:
    """The manifest of the dataset in ``data`` as a table: all its columns, or those of ``columns``
    that it has (older datasets lack some). None when the dataset has no manifest; a broken file is a
    ``PctpError`` naming it."""
    path = manifest_path(data)
    if not path.is_file():
        return None
    try:
        if columns is not None:
            names = set(pq.read_schema(path).names)
            columns = [c for c in columns if c in names]
        return pq.read_table(path, columns=None if columns is None else list(columns)).to_pandas()
    except Exception as e:  # noqa: BLE001 -- pyarrow raises several types for a broken file
        raise PctpError(f"{path}: not a readable manifest: {e}") from None
