"""Network recipes build with SUMO's tools, are cached by content, and user .net.xml/.osm files work."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pctp_sumo.generation import generate
from pctp_sumo.scenarios.mapcrop import NetworkMap
from pctp_sumo.sim.networks import build_network, resolve_network

REPO = Path(__file__).resolve().parents[1]
SHIPPED_OSM = REPO / "pctp_sumo" / "networks" / "samples" / "tiny-town.osm"


def tiny_osm() -> str:
    """A 3x3 street grid (~120 m blocks) around lat 52.52, lon 13.40, as OpenStreetMap XML."""
    lat0, lon0, step = 52.52, 13.40, 120.0
    dlat, dlon = step / 111_320.0, step / (111_320.0 * math.cos(math.radians(lat0)))
    nodes = [f'  <node id="{1 + r * 3 + c}" version="1" '
             f'lat="{lat0 + r * dlat:.7f}" lon="{lon0 + c * dlon:.7f}"/>'
             for r in range(3) for c in range(3)]  # fmt: skip
    ways, wid = [], 100
    for r in range(3):
        refs = "".join(f'<nd ref="{1 + r * 3 + c}"/>' for c in range(3))
        ways.append(f'  <way id="{wid}" version="1">{refs}<tag k="highway" v="residential"/>'
                    f'<tag k="name" v="Row {r}"/></way>')  # fmt: skip
        wid += 1
    for c in range(3):
        refs = "".join(f'<nd ref="{1 + r * 3 + c}"/>' for r in range(3))
        tags = '<tag k="highway" v="secondary"/><tag k="lanes" v="2"/>' if c == 1 else (
            '<tag k="highway" v="residential"/>')  # fmt: skip
        ways.append(f'  <way id="{wid}" version="1">{refs}{tags}</way>')
        wid += 1
    return '<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="pctp-sumo tests">\n' + (
        "\n".join(nodes + ways) + "\n</osm>\n")  # fmt: skip


def test_shipped_osm_is_the_generated_one() -> None:
    assert SHIPPED_OSM.read_text() == tiny_osm()


@pytest.mark.parametrize("name", ["grid", "spider", "rand", "roundabout", "highway", "urban"])
def test_network_recipes_build_and_cache(name: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    recipe = resolve_network(name)
    net = build_network(recipe)
    assert net.is_file() and net.parent == tmp_path / "networks"
    mtime = net.stat().st_mtime_ns
    assert build_network(recipe) == net and net.stat().st_mtime_ns == mtime  # served from the cache
    assert not [p for p in net.parent.iterdir() if p.name.startswith(".")]
    m = NetworkMap.from_net_xml(net)
    text = net.read_text()
    assert len(m.lane_json) > 10 and len(m.area_json) > 0
    if name == "roundabout":
        assert "<roundabout " in text
    if name == "highway":
        assert "AddedOnRampEdge" in text or "AddedOffRampEdge" in text or "AddedOffRampNode" in text
    if name == "urban":
        assert len(m.crossing_json) > 0 and 'allow="bicycle"' in text and 'allow="pedestrian"' in text
        assert any(b'"lane_type":"BIKE"' in f for f in m.lane_json)
    if name in ("grid", "spider", "urban"):
        assert 'type="traffic_light"' in text


def test_user_osm_and_net_files_generate(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "cache"))
    osm = resolve_network(str(SHIPPED_OSM))
    net = build_network(osm)
    assert net.suffixes[-2:] == [".net", ".xml"]
    (tmp_path / "mine.net.xml").write_bytes(net.read_bytes())
    recipe = (REPO / "datasets" / "tiny.toml").read_text()
    recipe = recipe.replace('["roundabout", "grid"]', f'["{SHIPPED_OSM}", "mine.net.xml"]')
    (tmp_path / "r.toml").write_text(recipe)
    summary = generate(tmp_path / "r.toml", tmp_path / "out", scenarios=6, workers=1, progress=False)
    assert summary["scenarios"] == 6


@pytest.mark.parametrize("name", ["grid", "urban"])
def test_one_lane_segment_per_junction_connection(name: str, tmp_path: Path, monkeypatch) -> None:
    """SUMO's chained internal pieces (left turns waiting inside the junction) merge into one segment
    per connection, as AV2 has; successors and predecessors agree and the shapes join up."""
    import xml.etree.ElementTree as ET

    import orjson

    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    net = build_network(resolve_network(name))
    m = NetworkMap.from_net_xml(net)
    lanes = {d["id"]: d for d in map(orjson.loads, m.lane_json)}
    root = ET.parse(net).getroot()
    kept = set(m.sumo_lane_index)
    via = [c for c in root.iter("connection")
           if not c.get("from", "").startswith(":") and c.get("via") in kept]  # fmt: skip
    chained = [c for c in root.iter("connection") if c.get("from", "").startswith(":") and c.get("via")]
    assert chained, "the network should have chained internal lanes to merge"
    internal = [d for d in lanes.values() if d["is_intersection"]]
    assert len(internal) == len({c.get("via") for c in via})  # one per connection
    assert not {c.get("via") for c in chained} & kept  # no later piece is a segment of its own

    def xy(p: dict) -> tuple[float, float]:
        return p["x"], p["y"]

    for d in lanes.values():
        for s in d["successors"]:
            assert d["id"] in lanes[s]["predecessors"]
            if d["is_intersection"] or lanes[s]["is_intersection"]:
                gap = math.dist(xy(d["centerline"][-1]), xy(lanes[s]["centerline"][0]))
                assert gap < 0.5, (d["id"], s, gap)
        for p in d["predecessors"]:
            assert d["id"] in lanes[p]["successors"]
    for d in internal:
        assert d["successors"] and all(not lanes[s]["is_intersection"] for s in d["successors"])
        assert d["predecessors"] and all(not lanes[p]["is_intersection"] for p in d["predecessors"])


def test_network_map_cache_matches_a_fresh_parse(tmp_path: Path, monkeypatch) -> None:
    from pctp_sumo.generation.mapcache import network_map

    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    net = build_network(resolve_network("roundabout"))
    network_map.cache_clear()
    first = network_map(net)
    (npz,) = (tmp_path / "maps").glob("*.npz")
    network_map.cache_clear()
    cached = network_map(net)  # now read from the .npz
    fresh = NetworkMap.from_net_xml(net)
    for kind in ("lane", "area", "crossing"):
        assert (
            getattr(cached, f"{kind}_json")
            == getattr(fresh, f"{kind}_json")
            == getattr(first, f"{kind}_json")
        )
        assert (getattr(cached, f"{kind}_box") == getattr(fresh, f"{kind}_box")).all()
    assert (cached.lane_ids == fresh.lane_ids).all() and cached.sumo_lane_index == fresh.sumo_lane_index
    points = fresh.lane_box[:3, :2]
    assert cached.local_map_json(points, 50.0) == fresh.local_map_json(points, 50.0)
    good = npz.read_bytes()
    for damaged in (b"not an npz", good[: len(good) // 2], good.replace(b'{"id":', b'{"ix":', 1)):
        npz.write_bytes(damaged)  # a damaged cache entry costs a parse, never an error
        network_map.cache_clear()
        assert network_map(net).lane_json == fresh.lane_json
    network_map.cache_clear()
    assert network_map(net).lane_json == fresh.lane_json
    network_map.cache_clear()
