"""Real road networks shipped by installed packages: each built-in one builds and yields scenarios
that pass the dataset checks, a RESCO network's shipped routes are cut and scaled deterministically,
a gzipped network is read, and a missing optional package is one line and exit 2."""

from __future__ import annotations

import gzip
import importlib.util
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from av2.datasets.motion_forecasting.scenario_serialization import load_argoverse_scenario_parquet
from av2.map.map_api import ArgoverseStaticMap

from pctp_sumo import cli
from pctp_sumo.errors import PctpError
from pctp_sumo.generation import generate
from pctp_sumo.generation.recipe import load_recipe
from pctp_sumo.scenarios.mapcrop import NetworkMap
from pctp_sumo.sim import packaged
from pctp_sumo.sim.networks import NETWORKS_DIR, build_network, load_network_recipe, resolve_network
from pctp_sumo.sim.shipped import ShippedRoutes, write_shipped

REPO = Path(__file__).resolve().parents[1]
HAVE_SUMO_RL = importlib.util.find_spec("sumo_rl") is not None
needs_sumo_rl = pytest.mark.skipif(not HAVE_SUMO_RL, reason="the optional cities extra (sumo-rl) is absent")

#: Every built-in network that a package ships: (name, needs sumo-rl).
REAL = sorted(
    (r.name, r.kind == "resco")
    for r in (load_network_recipe(p) for p in NETWORKS_DIR.glob("*.toml"))
    if r.kind in packaged.PACKAGED_KINDS
)


def test_the_cities_recipe_is_embedded_and_named_by_its_name(tmp_path: Path, monkeypatch) -> None:
    assert load_recipe("cities")[0] == load_recipe(REPO / "datasets" / "cities.toml")[0]
    assert load_recipe("default")[0] == load_recipe(None)[0]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PctpError, match=r"recipe 'citties' not found: .*cities, default"):
        load_recipe("citties")


def test_the_cities_recipe_mixes_five_real_networks() -> None:
    # read from the network recipes alone: resolving a RESCO network needs sumo-rl, which is optional
    recipe, _ = load_recipe("cities")
    assert len(recipe.networks) >= 5 and set(recipe.networks) <= {n for n, _ in REAL}


@pytest.mark.parametrize("name", [pytest.param(n, marks=needs_sumo_rl) if resco else n for n, resco in REAL])
def test_real_network_builds_into_a_map(name: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    recipe = resolve_network(name)
    net = build_network(recipe)
    assert net.name.endswith(".net.xml") and net.read_bytes()[:200].lstrip().startswith(b"<")
    assert build_network(recipe) == net  # cached (or used in place)
    m = NetworkMap.from_net_xml(net)
    assert len(m.lane_json) > 10 and len(m.area_json) > 0
    if recipe.kind == "resco":
        own = packaged.shipped_routes(recipe.kind, recipe.path, recipe.name)
        assert own is not None and own.name.endswith(".rou.xml")


@pytest.fixture(scope="module")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two scenarios from a short run of every built-in real network (RESCO ones with sumo-rl)."""
    root = tmp_path_factory.mktemp("cities")
    names = [n for n, resco in REAL if HAVE_SUMO_RL or not resco]
    (root / "r.toml").write_text(
        f'name = "citytest"\nnetworks = {names!r}\nscenarios_per_run = 2\nwarmup_s = 30.0\n'
        f"[scenarios]\ntrain = {2 * len(names)}\nval = 0\ntest = 0\n"
        "[demand]\ndensity = 4.0\nparked = 0.6\n"
        "[window]\nfocal_per_window = 2\n"
    )
    mp = pytest.MonkeyPatch()
    mp.setenv("PCTP_SUMO_CACHE", str(root / "cache"))
    generate(root / "r.toml", root / "out", workers=1, progress=False)
    mp.undo()
    return root / "out"


def test_every_real_network_yields_scenarios_that_pass_the_checks(real_dataset: Path, tmp_path: Path) -> None:
    from pctp_sumo.stats.datasheet import run_stats

    manifest = pq.read_table(real_dataset / "manifest.parquet").to_pandas()
    expected = {n for n, resco in REAL if HAVE_SUMO_RL or not resco}
    assert set(manifest.network) == expected
    for row in manifest.itertuples():
        folder = real_dataset / row.split / row.scenario_id
        sc = load_argoverse_scenario_parquet(folder / f"scenario_{row.scenario_id}.parquet")
        amap = ArgoverseStaticMap.from_json(folder / f"log_map_archive_{row.scenario_id}.json")
        assert sc.city_name == row.network and len(sc.timestamps_ns) == 110
        focal = next(t for t in sc.tracks if t.track_id == row.focal_track_id)
        assert amap.get_nearby_lane_segments(np.array(focal.object_states[49].position), 10.0)
    tally = run_stats(real_dataset, tmp_path / "sheet", progress=False)
    assert tally.scenes == len(manifest) and tally.track_steps > 1000
    assert (tally.bad_position, tally.bad_heading) == (0, 0)


def test_a_gzipped_net_xml_is_read(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "cache"))
    plain = build_network(resolve_network("roundabout"))
    gz = tmp_path / "mine.net.xml.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    recipe = resolve_network(str(gz))
    assert recipe.kind == "file"
    net = build_network(recipe)
    assert net.name.endswith(".net.xml") and net.read_bytes() == plain.read_bytes()
    assert len(NetworkMap.from_net_xml(net).lane_json) == len(NetworkMap.from_net_xml(plain).lane_json)
    # the packaged Ingolstadt network ships gzipped
    assert packaged.packaged_network("sumo_example", "fkk_in/ingolstadt.net.xml.gz", "x").name.endswith(".gz")
    bad = tmp_path / "bad.net.xml.gz"
    bad.write_bytes(b"not gzip at all")
    with pytest.raises(PctpError, match=r"bad\.net\.xml\.gz: not a readable gzip file"):
        build_network(resolve_network(str(bad)))


def test_missing_sumo_rl_is_one_line_and_exit_2(tmp_path: Path, monkeypatch, capsys) -> None:
    real_find_spec = importlib.util.find_spec

    def without_sumo_rl(name: str, *args, **kwargs):  # noqa: ANN202
        return None if name == packaged.RESCO_PACKAGE else real_find_spec(name, *args, **kwargs)

    monkeypatch.setattr(packaged.importlib.util, "find_spec", without_sumo_rl)
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "cache"))
    with pytest.raises(PctpError, match="needs the optional package sumo-rl"):
        build_network(resolve_network("cologne3"))
    out = tmp_path / "out"
    rc = cli.main(["generate", "--recipe", "cities", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "sumo-rl" in err and "pip install 'pctp-sumo[cities]'" in err
    assert not out.exists()


def test_unknown_packaged_network_names_what_is_shipped(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path))
    toml = tmp_path / "n.toml"
    toml.write_text('name = "nowhere"\nkind = "sumo_example"\npath = "nowhere/x.net.xml"\n')
    with pytest.raises(PctpError, match=r"ships no network 'nowhere/x.net.xml'.*bs3d/bs\.net\.xml"):
        build_network(load_network_recipe(toml))
    toml.write_text(
        'name = "nowhere"\nkind = "resco"\npath = "cologne3"\nnetconvert = ["--geometry.remove"]\n'
    )
    with pytest.raises(PctpError, match="would break its shipped routes"):
        load_network_recipe(toml)


def _route_file(path: Path, n: int = 400) -> Path:
    """A shipped-style route file: ``n`` cars (one named route, one embedded) and trips over 1000 s."""
    lines = ['<routes>', '  <vType id="pkw" vClass="passenger"/>', '  <vType id="b" vClass="bus"/>',
             '  <route id="r0" edges="a b"/>']  # fmt: skip
    for k in range(n):
        t = 5000.0 + 2.5 * k
        if k % 3 == 0:
            lines.append(f'  <trip id="t{k}" type="pkw" depart="{t:.2f}" from="a" to="b"/>')
        elif k % 3 == 1:
            lines.append(f'  <vehicle id="v{k}" type="b" depart="{t:.2f}" route="r0" arrival="9"/>')
        else:
            lines.append(f'  <vehicle id="v{k}" type="pkw" depart="{t:.2f}"><route edges="a b"/></vehicle>')
    path.write_text("\n".join([*lines, "</routes>\n"]))
    return path


def test_shipped_routes_are_cut_shifted_and_scaled_by_the_seed(tmp_path: Path) -> None:
    import xml.etree.ElementTree as ET

    src = _route_file(tmp_path / "own.rou.xml")

    def cut(scale: float, seed: int, name: str) -> tuple[int, bytes]:
        out = tmp_path / name
        n = write_shipped(src, ShippedRoutes(scale=scale), seed, 200.0, out)
        return n, out.read_bytes()

    n1, b1 = cut(1.0, 7, "a.xml")
    assert n1 == 80  # 200 s of a 2.5 s headway
    assert cut(1.0, 7, "b.xml") == (n1, b1)  # same seed, same bytes
    assert cut(1.0, 8, "c.xml")[1] != b1  # another seed, another window of the shipped period
    half, double = cut(0.5, 7, "h.xml")[0], cut(2.0, 7, "d.xml")[0]
    assert 25 <= half <= 55 and 150 <= double <= 160  # copies past the run's end are dropped
    root = ET.fromstring(b1)
    departs = [float(e.get("depart")) for e in root if e.tag in ("vehicle", "trip")]
    assert departs == sorted(departs) and 0.0 <= departs[0] and departs[-1] < 200.0
    types = {e.get("type") for e in root if e.tag in ("vehicle", "trip")}
    assert types == {"passengerdist", "busdist"}
    assert all(e.get("arrival") is None for e in root) and root.find("route").get("id") == "r0"
    ids = [e.get("id") for e in ET.fromstring(cut(2.0, 7, "d.xml")[1]) if e.tag != "route"]
    assert len(ids) == len(set(ids))
    with pytest.raises(ValueError, match="scale must be a finite number >= 0"):
        ShippedRoutes(scale=-1.0)
    with pytest.raises(ValueError, match="unknown class 'tram'"):
        ShippedRoutes(replaces=("tram",))
