"""The dataset manifest: one row per scenario, kept as per-run shards and joined at the end.

Shards live in ``<out>/.runs/<run_id>.parquet`` (their presence marks a finished run);
``<out>/manifest.parquet`` is rebuilt from them in plan order, so it is the same whatever the worker
count, backend or number of interruptions.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from pctp_sumo.constants import BEHAVIOUR_HORIZONS_S, MANIFEST_FILE
from pctp_sumo.fileio import atomic_path

if TYPE_CHECKING:
    from pctp_sumo.scenarios.windows import ScenarioInfo


def behaviour_column(seconds: int) -> str:
    """The manifest column of the focal behaviour over the first ``seconds`` of the future."""
    return f"focal_behaviour_{seconds}s"


SCHEMA = pa.schema(
    [
        ("scenario_id", pa.string()),
        ("split", pa.string()),
        ("network", pa.string()),
        ("run_id", pa.string()),
        ("run_seed", pa.int64()),
        ("window_start", pa.int64()),
        ("focal_track_id", pa.string()),
        ("focal_behaviour", pa.string()),
        *((behaviour_column(s), pa.string()) for s in BEHAVIOUR_HORIZONS_S),
        ("focal_object_type", pa.string()),
        ("num_tracks", pa.int64()),
        ("num_scored", pa.int64()),
        ("num_unscored", pa.int64()),
        ("num_fragments", pa.int64()),
        ("history", pa.int64()),
        ("future", pa.int64()),
        ("run_recorded_steps", pa.int64()),
    ]
)


def _value(labels: tuple, k: int) -> str | None:
    return labels[k].value if k < len(labels) and labels[k] is not None else None


def write_shard(
    path: Path,
    infos: list[ScenarioInfo],
    *,
    split: str,
    network: str,
    run_id: str,
    run_seed: int,
    history: int,
    future: int,
    recorded_steps: int,
) -> None:
    """One run's manifest rows: its scenarios' infos plus the run's own fields on every row."""
    n = len(infos)
    cols = {
        "scenario_id": [i.scenario_id for i in infos],
        "split": [split] * n,
        "network": [network] * n,
        "run_id": [run_id] * n,
        "run_seed": [run_seed] * n,
        "window_start": [i.window_start for i in infos],
        "focal_track_id": [i.focal_track_id for i in infos],
        "focal_behaviour": [i.focal_behaviour.value for i in infos],
        **{
            behaviour_column(s): [_value(i.behaviour_by_horizon, k) for i in infos]
            for k, s in enumerate(BEHAVIOUR_HORIZONS_S)
        },
        "focal_object_type": [i.focal_object_type.value for i in infos],
        "num_tracks": [i.num_tracks for i in infos],
        "num_scored": [i.num_scored for i in infos],
        "num_unscored": [i.num_unscored for i in infos],
        "num_fragments": [i.num_fragments for i in infos],
        "history": [history] * n,
        "future": [future] * n,
        "run_recorded_steps": [recorded_steps] * n,
    }
    pq.write_table(pa.table(cols, schema=SCHEMA), path)


def shard_count(path: Path) -> int:
    return pq.ParquetFile(path).metadata.num_rows


def build_manifest(out: Path, run_ids: list[str]) -> pa.Table:
    """Join the shards of ``run_ids`` (in that order) into ``<out>/manifest.parquet`` atomically."""
    tables = [pq.read_table(out / ".runs" / f"{r}.parquet") for r in run_ids]
    # shards of a dataset begun by an earlier version may lack newer columns: those read as null
    table = pa.concat_tables(tables, promote_options="default") if tables else SCHEMA.empty_table()
    table = table.select(SCHEMA.names) if set(SCHEMA.names) <= set(table.column_names) else table
    with atomic_path(out / MANIFEST_FILE) as tmp:
        pq.write_table(table, tmp)
    return table
