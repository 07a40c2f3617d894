"""The cache of parsed network maps: ``NetworkMap`` as a NumPy ``.npz`` of plain arrays, checked on read.

Parsing a network takes a third of a second, which every worker process and every ``generate`` call
would otherwise pay again for each network, so a parsed map is kept in
``$PCTP_SUMO_CACHE/maps/<network>-<key>.npz``, keyed by the network's bytes and the source of the code
that builds a map. The file holds only numbers and bytes (``np.load`` with ``allow_pickle=False``):
a cache is shared between users and CI, so nothing in it may run code. A file that is unreadable or
fails any check (names, dtypes, shapes, finite boxes, offsets, each fragment a JSON object with an
integer ``id``) is ignored and the network parsed again.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np
import orjson

from pctp_sumo import scenarios
from pctp_sumo.fileio import atomic_write, cache_dir
from pctp_sumo.scenarios.mapcrop import NetworkMap

#: Bumped when the layout of the arrays below changes.
MAP_CACHE_VERSION = 1
_KINDS = ("lane", "area", "crossing")


@lru_cache(maxsize=1)
def _map_code_digest() -> bytes:
    """The source of the code that builds a NetworkMap, so a cached map never outlives it."""
    h = hashlib.sha256(f"map-cache-v{MAP_CACHE_VERSION}".encode())
    for name in ("mapcrop.py", "export.py", "types.py"):
        h.update((Path(scenarios.__file__).parent / name).read_bytes())
    return h.digest()


def _pack(fragments: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    blob = np.frombuffer(b"".join(fragments), dtype=np.uint8)
    ends = np.cumsum([len(f) for f in fragments], dtype=np.int64)
    return blob, ends


def _unpack(blob: np.ndarray, ends: np.ndarray) -> list[bytes]:
    if blob.dtype != np.uint8 or blob.ndim != 1 or ends.dtype != np.int64 or ends.ndim != 1:
        raise ValueError("fragment arrays of the wrong type")
    starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
    if len(ends) and (ends[-1] != len(blob) or np.any(ends < starts)):
        raise ValueError("fragment offsets out of order")
    if not len(ends) and len(blob):
        raise ValueError("bytes without fragments")
    raw = blob.tobytes()
    out = [raw[a:b] for a, b in zip(starts.tolist(), ends.tolist())]
    for f in out:
        record = orjson.loads(f)
        if not (f.startswith(b'{"id":') and isinstance(record, dict) and isinstance(record.get("id"), int)):
            raise ValueError("a fragment is not a map element")
    return out


def map_to_npz(netmap: NetworkMap) -> bytes:
    """``netmap`` as the bytes of an ``.npz`` file of plain arrays."""
    arrays: dict[str, np.ndarray] = {"version": np.array([MAP_CACHE_VERSION], dtype=np.int64)}
    for kind in _KINDS:
        arrays[f"{kind}_json"], arrays[f"{kind}_ends"] = _pack(getattr(netmap, f"{kind}_json"))
        arrays[f"{kind}_box"] = np.asarray(getattr(netmap, f"{kind}_box"), dtype=np.float64).reshape(-1, 4)
    arrays["lane_ids"] = np.asarray(netmap.lane_ids, dtype=np.int64)
    arrays["sumo_lane_index"] = np.frombuffer(orjson.dumps(netmap.sumo_lane_index), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def map_from_npz(data: bytes) -> NetworkMap:
    """Inverse of ``map_to_npz``; ValueError (or an error of ``np.load``) on anything it did not write."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        expected = {"version", "lane_ids", "sumo_lane_index"} | {
            f"{k}_{part}" for k in _KINDS for part in ("json", "ends", "box")
        }
        if set(z.files) != expected or z["version"].tolist() != [MAP_CACHE_VERSION]:
            raise ValueError("not a map cache of this version")
        fields: dict[str, object] = {}
        for kind in _KINDS:
            frags = _unpack(z[f"{kind}_json"], z[f"{kind}_ends"])
            box = z[f"{kind}_box"]
            if box.dtype != np.float64 or box.shape != (len(frags), 4) or not np.isfinite(box).all():
                raise ValueError(f"{kind} boxes of the wrong shape or not finite")
            fields[f"{kind}_json"], fields[f"{kind}_box"] = frags, box
        lane_ids = z["lane_ids"]
        if lane_ids.dtype != np.int64 or lane_ids.shape != (len(fields["lane_json"]),):  # type: ignore[arg-type]
            raise ValueError("lane ids of the wrong shape")
        index = orjson.loads(z["sumo_lane_index"].tobytes())
        if not isinstance(index, dict) or not all(
            isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) for k, v in index.items()
        ):
            raise ValueError("SUMO lane index is not a table of lane ids")
        return NetworkMap(lane_ids=lane_ids, sumo_lane_index=index, **fields)  # type: ignore[arg-type]


@lru_cache(maxsize=32)  # a worker cycles through all networks of a recipe
def network_map(net: Path) -> NetworkMap:
    """``NetworkMap.from_net_xml(net)``, through the cache (see the module's docstring)."""
    try:
        data = net.read_bytes()
    except OSError:
        return NetworkMap.from_net_xml(net)  # raises the PctpError that names the file
    key = hashlib.sha256(_map_code_digest() + data).hexdigest()[:20]
    cached = cache_dir() / "maps" / f"{net.name.split('.')[0]}-{key}.npz"
    # an unreadable or invalid entry (damaged, or written by anything else) costs a parse, never an error
    with contextlib.suppress(OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return map_from_npz(cached.read_bytes())
    netmap = NetworkMap.from_net_xml(net)
    with contextlib.suppress(OSError):  # a read-only cache only costs the parse
        cached.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(cached, map_to_npz(netmap))
    return netmap
