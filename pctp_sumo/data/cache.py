"""The on-disk feature cache: built once per (dataset split, history length), read lazily.

Every ``SceneFeatures`` field is one flat binary file, the scenes' rows appended in scenario-id
order, plus per-scene offsets; a ``SceneCache`` memory-maps them on first access in each process, so
DataLoader workers and DDP ranks each open their own view and none holds the dataset in RAM. The full
recorded future is stored; horizons are cut at collate, so a horizon sweep trains on identical data.

The folder name carries a key over ``FEATURES_VERSION``, the history length and every scenario file's
name, size and mtime: a changed dataset gets a new folder (stale ones of the same split are removed).
A build writes into a temporary folder and renames it into place, so a half-built cache is never read.

Layout: ``<cache_root>/<split>-h<H>-<key>/{meta.json, <field>.bin, ...}``; ``cache_root`` defaults to
``<data>/.pctp_cache``, or ``$PCTP_SUMO_CACHE/<hash of the data path>`` when that variable is set (for
read-only dataset folders such as a shared copy of real AV2).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from pctp_sumo.constants import AV2_HISTORY_STEPS
from pctp_sumo.data.batch import FIELD_GROUPS, SceneFeatures
from pctp_sumo.data.features import FEATURES_VERSION, build_features
from pctp_sumo.data.reader import ScenarioFiles, list_scenarios, read_map, read_scenario
from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import cache_env, is_disk_full

# (field, group whose per-scene count offsets it); edges are stored (E, 2), transposed at read time.
_FIELDS: tuple[tuple[str, str], ...] = tuple((n, g) for g, names in FIELD_GROUPS.items() for n in names)
_GROUPS = tuple(FIELD_GROUPS)


def _scene_arrays(f: SceneFeatures) -> dict[str, np.ndarray]:
    out = {name: getattr(f, name) for name, _ in _FIELDS}
    out["polygon_edge_index"] = np.ascontiguousarray(f.polygon_edge_index.T)
    return out


def _build_one(files: ScenarioFiles, num_history: int) -> SceneFeatures:
    return build_features(read_scenario(files.parquet), read_map(files.map_json), num_history)


def _build_chunk(args: tuple[list[ScenarioFiles], int]) -> list[SceneFeatures]:
    chunk, num_history = args
    return [_build_one(f, num_history) for f in chunk]


def dataset_key(files: list[ScenarioFiles], num_history: int) -> str:
    """Hash of the features version, history length and each file's name, size and mtime."""
    h = hashlib.sha256(f"v{FEATURES_VERSION}/h{num_history}".encode())
    for f in files:
        for p in (f.parquet, f.map_json):
            st = p.stat()
            h.update(f"{p.parent.name}/{p.name}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def default_cache_root(data: Path) -> Path:
    env = cache_env()
    if env is not None:
        return env / hashlib.sha256(str(Path(data).resolve()).encode()).hexdigest()[:12]
    return Path(data) / ".pctp_cache"


def ensure_cache(
    data: str | Path,
    split: str,
    num_history: int = AV2_HISTORY_STEPS,
    *,
    workers: int | None = None,
    cache_root: str | Path | None = None,
    progress: bool = False,
) -> Path:
    """Build the cache of ``data/split`` if it is missing or stale; return its folder."""
    data = Path(data)
    files = list_scenarios(data, split)
    root = Path(cache_root) if cache_root is not None else default_cache_root(data)
    final = root / f"{split}-h{num_history}-{dataset_key(files, num_history)}"
    if (final / "meta.json").is_file():
        return final
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=root))
    except OSError as e:
        raise PctpError(
            f"{root}: cannot write the feature cache ({e}); set PCTP_SUMO_CACHE to a writable folder"
        ) from None
    try:
        try:
            _write(tmp, _iter_features(files, num_history, workers, progress, split), num_history)
        except OSError as e:
            if not is_disk_full(e):
                raise
            raise PctpError(
                f"{root}: disk full while building the feature cache of {data / split} ({e.strerror or e}); "
                "free some space (or set PCTP_SUMO_CACHE to another disk) and rerun the same command"
            ) from None
        try:
            os.replace(tmp, final)
        except OSError:  # another process (a DDP rank) finished the same build first: keep theirs
            if not (final / "meta.json").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for stale in root.glob(f"{split}-h{num_history}-*"):
        if stale != final:
            shutil.rmtree(stale, ignore_errors=True)
    return final


def _iter_features(
    files: list[ScenarioFiles], num_history: int, workers: int | None, progress: bool, split: str
) -> Iterator[SceneFeatures]:
    from tqdm import tqdm

    workers = (os.cpu_count() or 1) if workers is None else max(1, workers)
    bar = tqdm(total=len(files), desc=f"features {split}", unit="scn", disable=not progress)
    if workers == 1 or len(files) < 32:
        for f in files:
            yield _build_one(f, num_history)
            bar.update()
    else:
        # Chunks keep pickling overhead small; map() keeps scenario order whatever the worker count.
        size = max(1, min(64, len(files) // (workers * 4)))
        chunks = [(files[i : i + size], num_history) for i in range(0, len(files), size)]
        with ProcessPoolExecutor(workers) as pool:
            for scenes in pool.map(_build_chunk, chunks):
                yield from scenes
                bar.update(len(scenes))
    bar.close()


def _write(folder: Path, scenes: Iterator[SceneFeatures], num_history: int) -> None:
    handles = {name: open(folder / f"{name}.bin", "wb") for name, _ in _FIELDS}
    str_handles = {k: open(folder / f"{k}.bin", "wb") for k in ("scenario_id", "track_ids")}
    counts: dict[str, list[int]] = {g: [] for g in _GROUPS}
    str_len: dict[str, list[int]] = {"scenario_id": [], "track_ids": []}
    focal, num_future, specs = [], [], {}
    try:
        for scene in scenes:
            arrays = _scene_arrays(scene)
            for name, _group in _FIELDS:
                a = arrays[name]
                specs.setdefault(name, (a.dtype.str, list(a.shape[1:])))
                if (a.dtype.str, list(a.shape[1:])) != specs[name]:
                    raise PctpError(
                        f"scenario {scene.scenario_id}: {name} has shape {a.shape}, other scenes "
                        f"{specs[name][1]} (a different number of recorded steps?)"
                    )
                handles[name].write(np.ascontiguousarray(a).tobytes())
            for group, first in zip(
                _GROUPS, ("agent_type", "polygon_type", "point_type", "polygon_edge_type")
            ):
                counts[group].append(len(arrays[first]))
            for key, text in (("scenario_id", scene.scenario_id), ("track_ids", "\n".join(scene.track_ids))):
                raw = text.encode()
                str_handles[key].write(raw)
                str_len[key].append(len(raw))
            focal.append(scene.focal_index)
            num_future.append(scene.num_future)
    finally:
        for h in (*handles.values(), *str_handles.values()):
            h.close()
    offsets = {g: np.concatenate([[0], np.cumsum(c, dtype=np.int64)]) for g, c in counts.items()}
    offsets.update({k: np.concatenate([[0], np.cumsum(v, dtype=np.int64)]) for k, v in str_len.items()})
    np.savez(folder / "index.npz", focal_index=np.array(focal, np.int64), **offsets)
    meta = {
        "features_version": FEATURES_VERSION,
        "num_history": num_history,
        "num_scenes": len(focal),
        "num_future": min(num_future) if num_future else 0,
        "fields": {name: {"dtype": d, "shape": s} for name, (d, s) in specs.items()},
    }
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))


class SceneCache:
    """A cache folder as a sequence of ``SceneFeatures`` (a map-style torch Dataset).

    Files are memory-mapped lazily, once per process: pickling (DataLoader workers, spawn) carries
    only the folder path.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        try:
            meta = json.loads((self.folder / "meta.json").read_text())
        except (OSError, ValueError) as e:
            raise PctpError(f"{self.folder}: not a feature cache ({e})") from None
        if meta.get("features_version") != FEATURES_VERSION:
            raise PctpError(f"{self.folder}: cache of features version {meta.get('features_version')}")
        self.meta = meta
        self.num_history: int = meta["num_history"]
        self.num_future: int = meta["num_future"]
        self._index: dict[str, np.ndarray] | None = None
        self._maps: dict[str, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_index": None, "_maps": None}

    def __len__(self) -> int:
        return int(self.meta["num_scenes"])

    def _open(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        if self._maps is None:
            with np.load(self.folder / "index.npz") as z:
                self._index = {k: z[k] for k in z.files}
            maps = {}
            for name, spec in self.meta["fields"].items():
                path = self.folder / f"{name}.bin"
                dtype = np.dtype(spec["dtype"])
                row = int(np.prod(spec["shape"], dtype=np.int64)) * dtype.itemsize
                n = path.stat().st_size // row if row else 0
                maps[name] = (
                    np.memmap(path, dtype=dtype, mode="r", shape=(n, *spec["shape"]))
                    if n
                    else np.zeros((0, *spec["shape"]), dtype)
                )
            for key in ("scenario_id", "track_ids"):
                path = self.folder / f"{key}.bin"
                maps[key] = (
                    np.memmap(path, np.uint8, mode="r") if path.stat().st_size else np.zeros(0, np.uint8)
                )
            self._maps = maps
        assert self._index is not None
        return self._index, self._maps

    def _text(self, key: str, i: int) -> str:
        index, maps = self._open()
        return bytes(maps[key][index[key][i] : index[key][i + 1]]).decode()

    def scenario_id(self, i: int) -> str:
        return self._text("scenario_id", i)

    @property
    def scenario_ids(self) -> list[str]:
        return [self.scenario_id(i) for i in range(len(self))]

    def __getitem__(self, i: int) -> SceneFeatures:
        if not 0 <= i < len(self):
            raise IndexError(i)
        index, maps = self._open()
        arrays = {}
        for name, group in _FIELDS:
            a, b = index[group][i], index[group][i + 1]
            arrays[name] = np.array(maps[name][a:b])
        arrays["polygon_edge_index"] = np.ascontiguousarray(arrays["polygon_edge_index"].T)
        text = self._text("track_ids", i)
        return SceneFeatures(
            scenario_id=self.scenario_id(i),
            track_ids=text.split("\n") if text else [],
            focal_index=int(index["focal_index"][i]),
            **arrays,
        )


def open_split(
    data: str | Path,
    split: str,
    num_history: int = AV2_HISTORY_STEPS,
    *,
    workers: int | None = None,
    cache_root: str | Path | None = None,
    progress: bool = False,
) -> SceneCache:
    """Build (if needed) and open the cache of one split."""
    return SceneCache(
        ensure_cache(data, split, num_history, workers=workers, cache_root=cache_root, progress=progress)
    )
