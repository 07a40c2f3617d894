"""Bad input to ``pctp-sumo generate``: one clear line naming the cause, exit 2, no scenario folders."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.sim.runner import simulate
from pctp_sumo.sim.toolchain import sumo_home

TINY = (Path(__file__).resolve().parents[1] / "datasets" / "tiny.toml").read_text()


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path_factory.getbasetemp() / "bad-input-cache"))


def run_cli(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    rc = main(["generate", "--quiet", *args])
    err = capsys.readouterr().err.strip()
    return rc, err


def no_scenarios(out: Path) -> bool:
    return not out.exists() or not [p for p in out.glob("*/*") if p.parent.name in ("train", "val", "test")]


def write_recipe(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "r.toml"
    p.write_text(text)
    return p


def test_unknown_key(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    recipe = write_recipe(tmp_path, TINY.replace("[window]", "[window]\nhorizon = 3"))
    rc, err = run_cli(capsys, "--recipe", str(recipe), "--out", str(tmp_path / "o"))
    assert rc == 2 and len(err.splitlines()) == 1
    assert "r.toml" in err and "unknown key 'horizon'" in err
    assert no_scenarios(tmp_path / "o")


@pytest.mark.parametrize(
    ("old", "new", "expect"),
    [
        ("scenarios_per_run = 6", "scenarios_per_run = 0", "scenarios_per_run"),
        ("density = 1.0", 'density = "high"', "density must be a number"),
        ('networks = ["roundabout", "grid"]', 'networks = ["nowhere"]', "unknown network 'nowhere'"),
        ("future = 60", "future = 0", "future >= 1"),
    ],
)
def test_bad_value(tmp_path: Path, capsys: pytest.CaptureFixture, old: str, new: str, expect: str) -> None:
    assert old in TINY
    recipe = write_recipe(tmp_path, TINY.replace(old, new))
    rc, err = run_cli(capsys, "--recipe", str(recipe), "--out", str(tmp_path / "o"))
    assert rc == 2 and len(err.splitlines()) == 1 and expect in err, err
    assert no_scenarios(tmp_path / "o")


def test_broken_network_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "broken.net.xml").write_text("<net><edge id='a'><lane id='a_0' shape='0,0 1")
    recipe = write_recipe(tmp_path, TINY.replace('["roundabout", "grid"]', '["broken.net.xml"]'))
    rc, err = run_cli(capsys, "--recipe", str(recipe), "--out", str(tmp_path / "o"))
    assert rc == 2 and len(err.splitlines()) == 1
    assert "broken.net.xml" in err and "not a readable SUMO network" in err
    assert no_scenarios(tmp_path / "o")


def _disconnected_net(tmp_path: Path) -> Path:
    """Two one-way roads that do not meet: every trip between them is unroutable."""
    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="0"/>'
        '<node id="c" x="0" y="500"/><node id="d" x="300" y="500"/></nodes>'
    )
    (tmp_path / "e.edg.xml").write_text(
        '<edges><edge id="ab" from="a" to="b" numLanes="1"/>'
        '<edge id="dc" from="d" to="c" numLanes="1"/></edges>'
    )
    net = tmp_path / "island.net.xml"
    subprocess.run(
        [str(sumo_home() / "bin" / "netconvert"), "-n", str(tmp_path / "n.nod.xml"), "-e",
         str(tmp_path / "e.edg.xml"), "-o", str(net), "--no-warnings"],
        check=True, capture_output=True,
    )  # fmt: skip
    return net


def test_sumo_cannot_route(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    _disconnected_net(tmp_path)
    recipe = write_recipe(tmp_path, TINY.replace('["roundabout", "grid"]', '["island.net.xml"]'))
    rc, err = run_cli(capsys, "--recipe", str(recipe), "--out", str(tmp_path / "o"), "--workers", "1")
    assert rc == 2 and len(err.splitlines()) == 1
    assert "island.net.xml" in err and ("duarouter" in err or "randomTrips" in err), err
    assert no_scenarios(tmp_path / "o")
    assert (
        not list((tmp_path / "o" / ".staging").glob("*")) if (tmp_path / "o" / ".staging").exists() else True
    )


def test_sumo_fails_to_start_quotes_sumo(tmp_path: Path) -> None:
    net = _disconnected_net(tmp_path)
    with pytest.raises(PctpError, match=r"SUMO failed to start: .*missing\.rou\.xml"):
        simulate(net, [tmp_path / "missing.rou.xml"], seed=1, warmup_s=1.0, record_s=1.0)


def test_output_folder_not_writable(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc, err = run_cli(capsys, "--out", str(blocker / "out"), "--scenarios", "3")
    assert rc == 2 and len(err.splitlines()) == 1 and "not writable" in err and "file/out" in err


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="ray is installed")
def test_ray_backend_without_ray(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc, err = run_cli(capsys, "--out", str(tmp_path / "o"), "--backend", "ray", "--scenarios", "3")
    assert rc == 2 and "pip install 'pctp-sumo[ray]'" in err
    assert not (tmp_path / "o").exists()


def test_second_generate_on_the_same_folder_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import fcntl

    out = tmp_path / "o"
    recipe = write_recipe(tmp_path, TINY)
    rc, _ = run_cli(capsys, "--recipe", str(recipe), "--out", str(out), "--scenarios", "1", "--workers", "1")
    assert rc == 0
    with open(out / ".lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running generate holds it
        rc, err = run_cli(capsys, "--recipe", str(recipe), "--out", str(out), "--scenarios", "1")
    assert rc == 2 and "in use by another pctp-sumo generate" in err
