"""The one manifest reader: the columns asked for that the file has, None without a manifest, a
one-line error naming a broken file."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pctp_sumo.constants import MANIFEST_FILE
from pctp_sumo.data.manifest import has_manifest, read_manifest
from pctp_sumo.errors import PctpError


def test_reads_the_columns_it_has(tmp_path: Path) -> None:
    pd.DataFrame(
        {"scenario_id": ["a", "b"], "focal_track_id": ["1", "2"], "split": ["val", "val"]}
    ).to_parquet(tmp_path / MANIFEST_FILE)
    assert has_manifest(tmp_path)
    m = read_manifest(tmp_path, ["scenario_id", "focal_track_id", "focal_behaviour_12s"])
    assert list(m.columns) == ["scenario_id", "focal_track_id"]
    assert m["focal_track_id"].tolist() == ["1", "2"]
    assert list(read_manifest(tmp_path).columns) == ["scenario_id", "focal_track_id", "split"]


def test_no_manifest_is_none(tmp_path: Path) -> None:
    assert not has_manifest(tmp_path)
    assert read_manifest(tmp_path) is None


def test_a_broken_manifest_names_the_file(tmp_path: Path) -> None:
    (tmp_path / MANIFEST_FILE).write_bytes(b"not parquet")
    with pytest.raises(PctpError, match=f"{MANIFEST_FILE}: not a readable manifest"):
        read_manifest(tmp_path, ["scenario_id"])
