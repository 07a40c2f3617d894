"""Feature cache: same scenes as direct building, lazy and picklable, parallel = serial, rebuilt on change."""

from __future__ import annotations

import dataclasses
import os
import pickle

import numpy as np
import pytest

from pctp_sumo.data.cache import SceneCache, ensure_cache, open_split
from pctp_sumo.data.features import build_features
from pctp_sumo.data.reader import read_map, read_scenario
from pctp_sumo.errors import PctpError


def _assert_same(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


def test_cache_round_trip_equals_direct_features(tmp_path, write_dataset):
    root = write_dataset(tmp_path / "ds", {"train": 3})
    cache = open_split(root, "train", workers=1)
    assert len(cache) == 3 and cache.num_future == 60 and cache.num_history == 50
    assert cache.scenario_ids == ["train0000", "train0001", "train0002"]
    for i, sid in enumerate(cache.scenario_ids):
        d = root / "train" / sid
        ref = build_features(
            read_scenario(d / f"scenario_{sid}.parquet"), read_map(d / f"log_map_archive_{sid}.json")
        )
        _assert_same(cache[i], ref)
    with pytest.raises(IndexError):
        cache[3]
    # pickles without its memory maps (DataLoader workers, DDP spawn) and still reads
    clone = pickle.loads(pickle.dumps(cache))
    assert clone._maps is None
    _assert_same(clone[1], cache[1])


def test_parallel_build_is_byte_identical(tmp_path, write_dataset):
    root = write_dataset(tmp_path / "ds", {"train": 40})
    serial = ensure_cache(root, "train", workers=1, cache_root=tmp_path / "c1")
    parallel = ensure_cache(root, "train", workers=2, cache_root=tmp_path / "c2")
    names = sorted(p.name for p in serial.iterdir())
    assert names == sorted(p.name for p in parallel.iterdir())
    for n in names:
        if n.endswith(".bin"):
            assert (serial / n).read_bytes() == (parallel / n).read_bytes(), n


def test_cache_reused_then_rebuilt_on_change(tmp_path, write_dataset, write_scenario):
    root = write_dataset(tmp_path / "ds", {"train": 2})
    first = ensure_cache(root, "train", workers=1)
    assert ensure_cache(root, "train", workers=1) == first
    # a different history length is a different cache, the first one stays
    other = ensure_cache(root, "train", num_history=30, workers=1)
    assert other != first and first.exists() and SceneCache(other)[0].target.shape[1] == 80
    write_scenario(root / "train", "train0099", np.random.default_rng(9))
    rebuilt = ensure_cache(root, "train", workers=1)
    assert rebuilt != first and not first.exists() and len(SceneCache(rebuilt)) == 3
    # no temporary folders left behind
    assert not [p for p in rebuilt.parent.iterdir() if ".tmp-" in p.name]


def test_corrupt_scenario_names_file_and_leaves_no_cache(tmp_path, write_dataset):
    root = write_dataset(tmp_path / "ds", {"train": 3})
    bad = root / "train" / "train0001" / "scenario_train0001.parquet"
    bad.write_bytes(b"not parquet at all")
    with pytest.raises(PctpError, match="scenario_train0001.parquet"):
        ensure_cache(root, "train", workers=1)
    cache_root = root / ".pctp_cache"
    assert not cache_root.exists() or not list(cache_root.iterdir())


def test_missing_split_and_env_cache_root(tmp_path, monkeypatch, write_dataset):
    root = write_dataset(tmp_path / "ds", {"train": 1})
    with pytest.raises(PctpError, match="no such split"):
        ensure_cache(root, "val")
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "elsewhere"))
    folder = ensure_cache(root, "train", workers=1)
    assert str(folder).startswith(str(tmp_path / "elsewhere")) and not (root / ".pctp_cache").exists()
    assert os.access(folder / "meta.json", os.R_OK)
