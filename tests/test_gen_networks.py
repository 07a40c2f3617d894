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
