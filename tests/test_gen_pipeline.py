"""End to end: a tiny recipe through the real SUMO into the AV2 layout, loaded back with the real av2."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
from av2.map.map_api import ArgoverseStaticMap

from pctp_sumo.generation import generate

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "datasets" / "tiny.toml"


def tree_digest(root: Path) -> dict[str, str]:
    """Relative path → sha256 of every file under ``root``."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> Path:
    mp = pytest.MonkeyPatch()
    mp.setenv("PCTP_SUMO_CACHE", str(cache))
    out = tmp_path_factory.mktemp("gen") / "tiny"
    generate(TINY, out, workers=1, progress=False)
    mp.undo()
    return out


def test_layout_and_av2_loads_every_scenario(dataset: Path) -> None:
    manifest = pq.read_table(dataset / "manifest.parquet").to_pandas()
    assert len(manifest) == 24
    assert manifest.split.value_counts().to_dict() == {"train": 16, "val": 4, "test": 4}
    assert (dataset / "dataset.json").is_file()
    assert not (dataset / ".staging").exists() or not list((dataset / ".staging").iterdir())
    for row in manifest.itertuples():
        folder = dataset / row.split / row.scenario_id
        assert "_" not in row.scenario_id
        sc = load_argoverse_scenario_parquet(folder / f"scenario_{row.scenario_id}.parquet")
        amap = ArgoverseStaticMap.from_json(folder / f"log_map_archive_{row.scenario_id}.json")
        assert sc.scenario_id == row.scenario_id and sc.focal_track_id == row.focal_track_id
        assert len(sc.timestamps_ns) == 110 and sc.city_name == row.network
        tracks = {t.track_id: t for t in sc.tracks}
        focal, av = tracks[row.focal_track_id], tracks["AV"]
        assert focal.category.value == 3 and len(focal.object_states) == 110
        assert av.category.value == 1 and len(av.object_states) == 110
        assert sum(t.category.value == 3 for t in sc.tracks) == 1
        assert focal.object_type.value == row.focal_object_type
        steps = [s.timestep for s in focal.object_states]
        assert steps == list(range(110))
        assert [s.observed for s in focal.object_states] == [t < 50 for t in range(110)]
        # every track stays within the 100 m observation range of the AV
        av_xy = np.array([s.position for s in av.object_states])
        for t in sc.tracks:
            xy = np.array([s.position for s in t.object_states])
            ts = [s.timestep for s in t.object_states]
            assert np.linalg.norm(xy - av_xy[ts], axis=1).max() <= 100.0 + 1e-6
        assert len(amap.vector_lane_segments) > 0 and len(amap.vector_drivable_areas) > 0
        # the map covers the focal agent: some lane lies within 10 m of its last observed position
        fxy = np.array(focal.object_states[49].position)
        near = amap.get_nearby_lane_segments(fxy, 10.0)
        assert near, f"no lane near the focal agent in {row.scenario_id}"
    assert manifest.num_tracks.min() >= 2


def test_splits_are_made_by_run(dataset: Path) -> None:
    manifest = pq.read_table(dataset / "manifest.parquet").to_pandas()
    assert manifest.scenario_id.is_unique
    splits_per_run = manifest.groupby("run_id").split.nunique()
    assert (splits_per_run == 1).all()
    seeds = manifest.groupby("split").run_seed.apply(set)
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"])
    assert not (seeds["val"] & seeds["test"])
    on_disk = {
        p.name for p in dataset.glob("*/*") if p.is_dir() and p.parent.name in ("train", "val", "test")
    }
    assert on_disk == set(manifest.scenario_id)


def test_same_bytes_with_two_workers(dataset: Path, tmp_path: Path, cache: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(cache))
    out = tmp_path / "tiny2"
    generate(TINY, out, workers=2, progress=False)
    assert tree_digest(out) == tree_digest(dataset)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="the optional ray extra is not installed")
def test_same_bytes_on_the_ray_backend(dataset: Path, tmp_path: Path, cache: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(cache))
    out = tmp_path / "tiny_ray"
    generate(TINY, out, workers=2, backend="ray", progress=False)
    assert tree_digest(out) == tree_digest(dataset)


def test_rerun_on_a_finished_dataset_changes_nothing(dataset: Path, cache: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(cache))
    before = tree_digest(dataset)
    summary = generate(TINY, dataset, workers=1, progress=False)
    assert summary["scenarios"] == 24
    assert tree_digest(dataset) == before


def test_resume_after_kill_gives_the_same_tree(dataset: Path, tmp_path: Path, cache: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    env = {**os.environ, "PCTP_SUMO_CACHE": str(cache)}
    cmd = [
        sys.executable,
        "-m",
        "pctp_sumo",
        "generate",
        "--recipe",
        str(TINY),
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(cmd + ["--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline and not list((out / ".runs").glob("*.parquet")) and proc.poll() is None:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    shards = list((out / ".runs").glob("*.parquet"))
    assert 1 <= len(shards) < 6, "the kill should land after the first run and before the last"
    assert not (out / "manifest.parquet").exists()
    res = subprocess.run(cmd + ["--quiet"], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert tree_digest(out) == tree_digest(dataset)


def test_generated_dataset_has_no_impossible_steps(dataset: Path, tmp_path: Path) -> None:
    from pctp_sumo.stats.datasheet import run_stats

    tally = run_stats(dataset, tmp_path / "sheet", progress=False)
    assert tally.scenes == 24 and tally.track_steps > 10_000
    assert (tally.bad_position, tally.bad_heading) == (0, 0)
    # the manifest's per-horizon labels are tallied at every horizon the 6 s future covers
    assert sum(tally.behaviour_by_horizon[3].values()) == sum(tally.behaviour_by_horizon[6].values()) == 24
    assert (
        not tally.behaviour_by_horizon[9]
        and "Manifest labels over each horizon" in (tmp_path / "sheet" / "datasheet.md").read_text()
    )


def test_behaviour_is_labelled_at_each_horizon_the_future_covers(dataset: Path) -> None:
    """3 s and 6 s labels on the tiny recipe's 6 s future (the 6 s one is the full-future label), none
    beyond; a lane change or turn inside the first 3 s is still one at 6 s."""
    m = pq.read_table(dataset / "manifest.parquet").to_pandas()
    assert m["focal_behaviour_6s"].tolist() == m["focal_behaviour"].tolist()
    assert m["focal_behaviour_3s"].notna().all()
    assert m["focal_behaviour_9s"].isna().all() and m["focal_behaviour_12s"].isna().all()
    early = m["focal_behaviour_3s"].str.startswith("lane_change")
    assert (m.loc[early, "focal_behaviour_6s"].str.startswith(("lane_change", "left", "right", "u_"))).all()


def test_parked_cars_are_static_context(dataset: Path) -> None:
    """Cars parked in SUMO's roadside parking areas come out as AV2 ``static`` tracks that never move,
    are never scored, never the ego and never focal."""
    import pyarrow.compute as pc

    seen = 0
    for path in sorted(dataset.glob("*/*/scenario_*.parquet")):
        t = pq.read_table(path)
        static = t.filter(pc.equal(t.column("object_type"), "static"))
        if static.num_rows == 0:
            continue
        seen += 1
        assert set(static.column("object_category").to_pylist()) <= {0, 1}
        assert "AV" not in static.column("track_id").to_pylist()
        assert t.column("focal_track_id")[0].as_py() not in static.column("track_id").to_pylist()
        v = np.hypot(static.column("velocity_x").to_numpy(), static.column("velocity_y").to_numpy())
        assert v.max() == 0.0
    assert seen >= 12  # of 24 scenes
