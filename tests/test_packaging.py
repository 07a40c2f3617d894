"""The wheel is self-contained: built from the sources, installed into a fresh virtual environment and
run from a folder outside the repository, it generates a dataset from the embedded default recipe
(whose networks are package data), lists the shipped recipes and specs, writes the datasheet, trains a
tiny run and runs the shipped smoke sweep by name (cut to one cell with ``--set``).

The fresh environment gets its third-party dependencies (torch, libsumo, ...) from the running
interpreter's site-packages through a ``.pth`` file, so nothing is downloaded; ``pctp_sumo`` itself
comes only from the wheel (checked). It takes minutes: deselect with ``-m "not slow"``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pyarrow.parquet as pq
import pytest

REPO = Path(__file__).resolve().parents[1]


def _sources(dest: Path) -> Path:
    """The repository's tracked files (no build leftovers, no data), copied to ``dest``."""
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True)
    for name in files.stdout.splitlines():
        src = REPO / name
        if src.is_symlink():  # pctp_sumo/networks -> ../networks: the wheel build follows it
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            (dest / name).symlink_to(os.readlink(src))
        elif src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


@pytest.mark.slow
def test_wheel_installs_and_generates_the_default_recipe(tmp_path: Path) -> None:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git checkout to list the sources")
    src = _sources(tmp_path / "src")
    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(src),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheels.glob("pctp_sumo-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    Path(site, "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            str(wheel),
        ],
        check=True,
        capture_output=True,
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PCTP_SUMO_CACHE"] = str(tmp_path / "cache")
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run(
        [python, "-c", "import pctp_sumo; print(pctp_sumo.__file__)"],
        cwd=work, env=env, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    assert Path(where).is_relative_to(venv), where
    out = work / "ds"
    res = subprocess.run(
        [
            venv / "bin" / "pctp-sumo",
            "generate",
            "--out",
            str(out),
            "--scenarios",
            "6",
            "--workers",
            "1",
            "--quiet",
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    manifest = pq.read_table(out / "manifest.parquet")
    splits = set(manifest.column("split").to_pylist())
    assert manifest.num_rows == 6 and splits == {"train", "val", "test", "dev"}
    assert len(set(manifest.column("network").to_pylist())) >= 2  # the default mix, from package data

    def tool(*args: str) -> subprocess.CompletedProcess:
        res = subprocess.run(
            [venv / "bin" / "pctp-sumo", *args], cwd=work, env=env, capture_output=True, text=True
        )
        assert res.returncode == 0, f"{args}: {res.stderr[-2000:]}"
        return res

    # the shipped recipes and specs, by name, with no checkout in sight
    listed = tool("list").stdout
    assert "long12s" in listed and "smoke" in listed and "horizon_sweep" in listed
    tool("stats", str(out), "--quiet")
    assert (out / "datasheet" / "datasheet.md").is_file()
    train = tool("train", "--data", str(out), "--config", "tiny", "--epochs", "1", "--out", "run", "--quiet")
    assert (
        "train: best val brier_minFDE_6" in train.stdout
        and (work / "run" / "checkpoints" / "best.pt").is_file()
    )
    # the shipped smoke sweep by name, cut to one PCTP cell on the dataset above (its recipe and size)
    tool(
        "sweep", "smoke", "--quiet", "--method", "pctp", "--epochs", "1",
        "--set", 'data.path="ds"', "--set", 'data.recipe="default"', "--set", "data.scenarios=6",
        "--set", "seeds=[0]", "--set", "horizons_s=[6]", "--set", "schedule_horizons_s=[6]",
        "--set", "schedules=[]", "--set", "ablations=[]",
    )  # fmt: skip
    report = tmp_path / "cache" / "sweeps" / "smoke" / "report" / "report.md"
    assert report.is_file(), "the report goes beside the cells, not into a checkout"
