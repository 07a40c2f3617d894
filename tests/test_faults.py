"""Fault injection through the CLI, one table row per bad input or broken environment.

Every row builds its fault in a fresh folder, runs ``pctp-sumo`` in-process and checks the promise of
the README: exit code 2, exactly one line on stderr (``pctp-sumo CMD: error: ...``) that matches the
row's pattern (which names the file or setting at fault), and nothing half-written (a row's ``clean``
check, plus no temporary file left anywhere under its folder). Rows with ``rc=0`` are inputs that
must be *accepted* with a useful result (a sweep without PCTP still gets its report).

The runs and the dataset the rows share are built once per session with the ``tiny`` preset.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import importlib.util
import json
import os
import pickle
import re
import shutil
import subprocess
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from pctp_sumo.cli import main

# ---------------------------------------------------------------------------------------------- world


@dataclass
class World:
    """What the rows share (read-only for them: a row that edits something copies it first)."""

    data: Path  # hand-made AV2 dataset: train 4, val 2, with a manifest
    pctp: Path  # a finished tiny pctp run on ``data``
    cv: Path  # a finished cv run on ``data``
    tiny_recipe: str


@pytest.fixture(scope="session")
def world(tmp_path_factory: pytest.TempPathFactory, write_dataset, tiny_recipe: str) -> World:
    from pctp_sumo.training import train

    root = tmp_path_factory.mktemp("faults-world")
    data = write_dataset(root / "data", {"train": 4, "val": 2})
    ids = sorted(p.name for p in (data / "val").iterdir())
    pq.write_table(
        pa.table(
            {"scenario_id": ids, "split": ["val"] * len(ids), "focal_behaviour": ["straight"] * len(ids)}
        ),
        data / "manifest.parquet",
    )
    one_epoch = {"preset": "tiny", "train": {"epochs": 1}}
    pctp = train(data, one_epoch, root / "pctp", progress=False)
    cv = train(data, {**one_epoch, "model": {"method": "cv"}}, root / "cv", progress=False)
    return World(data, pctp, cv, tiny_recipe)


@dataclass
class Ctx:
    """A row's workspace."""

    tmp: Path
    world: World
    monkeypatch: pytest.MonkeyPatch

    def file(self, name: str, content: str | bytes) -> Path:
        p = self.tmp / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content if isinstance(content, bytes) else content.encode())
        return p

    def recipe(self, old: str = "", new: str = "") -> Path:
        assert old in self.world.tiny_recipe, old
        return self.file("recipe.toml", self.world.tiny_recipe.replace(old, new))

    def copy_run(self, run: Path) -> Path:
        return Path(shutil.copytree(run, self.tmp / "run"))

    def copy_data(self) -> Path:
        return Path(shutil.copytree(self.world.data, self.tmp / "data"))

    def scenario_dir(self, data: Path | None = None) -> Path:
        return sorted(((data or self.world.data) / "val").iterdir())[0]

    def readonly(self) -> Path:
        """A folder nobody can write in (for root, whom permissions do not stop: a read-only mount)."""
        d = self.tmp / "ro"
        d.mkdir()
        if os.geteuid() != 0:
            d.chmod(0o555)
            _UNDO.append(lambda: d.chmod(0o755))
            return d
        res = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True
        )
        if res.returncode != 0:
            pytest.skip("no way to make a read-only folder here (root without mount)")
        _UNDO.append(lambda: subprocess.run(["umount", str(d)], check=False))
        return d


_UNDO: list[Callable[[], object]] = []  # what a row's teardown must undo (mounts, modes, held locks)


@pytest.fixture()
def ctx(tmp_path: Path, world: World, monkeypatch: pytest.MonkeyPatch) -> Iterator[Ctx]:
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "cache"))
    yield Ctx(tmp_path, world, monkeypatch)
    while _UNDO:
        _UNDO.pop()()


# ------------------------------------------------------------------------------------------- builders


def _edit_scenario(data: Path, edit: Callable[[pa.Table], pa.Table]) -> Path:
    """Rewrite the first val scenario of ``data`` through ``edit``; return its Parquet path."""
    d = sorted((data / "val").iterdir())[0]
    path = d / f"scenario_{d.name}.parquet"
    pq.write_table(edit(pq.read_table(path)), path)
    return path


def _set_column(table: pa.Table, name: str, values: pa.Array) -> pa.Table:
    return table.set_column(table.schema.get_field_index(name), name, values)


def _nan_position(table: pa.Table) -> pa.Table:
    x = table.column("position_x").to_numpy().copy()
    x[5] = np.nan
    return _set_column(table, "position_x", pa.array(x))


def _inf_velocity(table: pa.Table) -> pa.Table:
    v = table.column("velocity_y").to_numpy().copy()
    v[-1] = np.inf
    return _set_column(table, "velocity_y", pa.array(v))


def _string_positions(table: pa.Table) -> pa.Table:
    return _set_column(
        table, "position_x", pa.array([f"{v:.3f}" for v in table.column("position_x").to_pylist()])
    )


def _string_categories(table: pa.Table) -> pa.Table:
    return _set_column(table, "object_category", pa.array(["FOCAL_TRACK"] * table.num_rows))


def _unknown_category(table: pa.Table) -> pa.Table:
    return _set_column(table, "object_category", pa.array([7] * table.num_rows, pa.int64()))


def _duplicated_rows(table: pa.Table) -> pa.Table:
    return pa.concat_tables([table, table.slice(10, 3)])


def _shared_track_id(table: pa.Table) -> pa.Table:
    """The pedestrian (track '3') renamed to a vehicle's id: two tracks, one id."""
    ids = ["2" if v == "3" else v for v in table.column("track_id").to_pylist()]
    return _set_column(table, "track_id", pa.array(ids))


def _float_timesteps(table: pa.Table) -> pa.Table:
    t = table.column("timestep").to_numpy().astype(np.float64)
    t[0] += 0.5
    return _set_column(table, "timestep", pa.array(t))


def _huge_position(table: pa.Table) -> pa.Table:
    x = table.column("position_x").to_numpy().copy()
    x[7] = 1e300
    return _set_column(table, "position_x", pa.array(x))


def _huge_num_timestamps(table: pa.Table) -> pa.Table:
    return _set_column(table, "num_timestamps", pa.array([10**12] * table.num_rows, pa.int64()))


def _disconnected_net(c: Ctx) -> Path:
    from pctp_sumo.sim.toolchain import sumo_home

    c.file("n.nod.xml", '<nodes><node id="a" x="0" y="0"/><node id="b" x="300" y="0"/>'
           '<node id="c" x="0" y="500"/><node id="d" x="300" y="500"/></nodes>')  # fmt: skip
    c.file("e.edg.xml", '<edges><edge id="ab" from="a" to="b" numLanes="1"/>'
           '<edge id="dc" from="d" to="c" numLanes="1"/></edges>')  # fmt: skip
    net = c.tmp / "island.net.xml"
    subprocess.run(
        [str(sumo_home() / "bin" / "netconvert"), "-n", str(c.tmp / "n.nod.xml"),
         "-e", str(c.tmp / "e.edg.xml"), "-o", str(net), "--no-warnings"],
        check=True, capture_output=True,
    )  # fmt: skip
    return net


def _gen(c: Ctx, recipe: Path | None, *extra: str) -> list[str]:
    args = ["generate", "--quiet", "--out", str(c.tmp / "out"), "--workers", "1"]
    return args + (["--recipe", str(recipe)] if recipe is not None else []) + list(extra)


def _train(
    c: Ctx, *extra: str, data: Path | None = None, out: Path | None = None, config: str | Path | None = "tiny"
) -> list[str]:
    argv = [
        "train",
        "--quiet",
        "--data",
        str(data or c.world.data),
        "--out",
        str(out or c.tmp / "run"),
        *extra,
    ]
    return argv + (["--config", str(config)] if config is not None else [])


def _disk_full_after(c: Ctx, n: int) -> None:
    """Let ``n`` scenario maps be written, then fail every further one as a full disk does."""
    original = Path.write_bytes
    count = {"maps": 0}

    def write_bytes(self: Path, data: bytes) -> int:
        if self.name.startswith("log_map_archive_"):
            count["maps"] += 1
            if count["maps"] > n:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return original(self, data)

    c.monkeypatch.setattr(Path, "write_bytes", write_bytes)


def _hold_generate_lock(c: Ctx) -> list[str]:
    out = c.tmp / "out"
    out.mkdir()
    held = open(out / ".lock", "w")  # noqa: SIM115 (closed by the row's teardown)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running generate holds it
    _UNDO.append(held.close)
    return _gen(c, None, "--scenarios", "1")


def _sweep_spec(c: Ctx, body: str, data: Path | None = None, horizons: str = "[3]") -> Path:
    text = f'title = "faults"\npreset = "tiny"\nruns = "{c.tmp / "cells"}"\nhorizons_s = {horizons}\n{body}\n'
    text += f'[data]\npath = "{data or c.world.data}"\n'
    return c.file("spec.toml", text)


def _nan_loss_at_first_step(c: Ctx) -> None:
    from pctp_sumo.model import Predictor

    original = Predictor.loss

    def poisoned(self, *args):
        total, parts = original(self, *args)
        return total * float("nan"), parts

    c.monkeypatch.setattr(Predictor, "loss", poisoned)


# ------------------------------------------------------------------------------------------- checks


def no_scenarios(c: Ctx) -> bool:
    out = c.tmp / "out"
    return not [p for split in ("train", "val", "test") for p in (out / split).glob("*")]


def no_run(c: Ctx) -> bool:
    run = c.tmp / "run"
    return not (run / "config.json").exists() and not (run / "checkpoints").exists()


def no_metrics(c: Ctx) -> bool:
    written = [p for p in c.tmp.rglob("*") if p.name.startswith(("m.", "metrics.")) or "submission" in p.name]
    return not written and not (c.world.cv / "eval").exists()


def no_png(c: Ctx) -> bool:
    return not list(c.tmp.rglob("*.png"))


def run_unchanged(c: Ctx) -> bool:
    """A resume that was refused did not touch the run (its log has the one epoch it had)."""
    log = (c.tmp / "run" / "log.csv").read_text().strip().splitlines()
    return len(log) == 2


def nan_loss_claims_nothing(c: Ctx) -> bool:
    return not (c.tmp / "run" / "checkpoints" / "last.pt").exists()


def disk_full_resumes(c: Ctx) -> bool:
    """Staging gone; a rerun with space finishes the dataset with the bytes of an uninterrupted run."""
    out = c.tmp / "out"
    if list((out / ".staging").glob("*")) if (out / ".staging").exists() else False:
        return False
    c.monkeypatch.undo()
    c.monkeypatch.setenv("PCTP_SUMO_CACHE", str(c.tmp / "cache"))
    argv = _gen(c, c.tmp / "recipe.toml", "--scenarios", "3")
    assert main(argv) == 0
    fresh = c.tmp / "fresh"
    assert main([*argv[:2], "--out", str(fresh), *argv[4:]]) == 0
    return (out / "manifest.parquet").read_bytes() == (fresh / "manifest.parquet").read_bytes()


def report_written(c: Ctx) -> bool:
    md = (c.tmp / "report" / "report.md").read_text()
    return "could not be computed" in md or "was not computed" in md


# --------------------------------------------------------------------------------------------- table


@dataclass(frozen=True)
class Fault:
    name: str
    argv: Callable[[Ctx], list[str]]
    expect: str  # regex the error line must match (empty for rc=0 rows)
    clean: Callable[[Ctx], bool] | None = None
    case: int | None = None  # the number of the case in the bad-input list this row fixed, if any
    rc: int = 2
    skip: str | None = None


W = "[window]\nhistory = 50"

FAULTS: list[Fault] = [
    # --- generate: the recipe
    Fault(
        "gen unknown recipe key",
        lambda c: _gen(c, c.recipe("[window]", "[window]\nhorizon = 3")),
        r"recipe\.toml: unknown key 'horizon' in \[window\]",
        no_scenarios,
    ),
    Fault(
        "gen scenarios_per_run 0",
        lambda c: _gen(c, c.recipe("scenarios_per_run = 6", "scenarios_per_run = 0")),
        r"recipe\.toml: .*scenarios_per_run >= 1",
        no_scenarios,
    ),
    Fault(
        "gen density as a string",
        lambda c: _gen(c, c.recipe("density = 1.0", 'density = "high"')),
        r"recipe\.toml: demand\.density must be a number",
        no_scenarios,
    ),
    Fault(
        "gen unknown network",
        lambda c: _gen(c, c.recipe('["roundabout", "grid"]', '["nowhere"]')),
        r"unknown network 'nowhere'",
        no_scenarios,
    ),
    Fault(
        "gen future 0",
        lambda c: _gen(c, c.recipe("future = 60", "future = 0")),
        r"recipe\.toml: window: .*future >= 1",
        no_scenarios,
    ),
    Fault(
        "gen history 1e9",
        lambda c: _gen(c, c.recipe(W, "[window]\nhistory = 1000000000")),
        r"recipe\.toml: window: history = 1000000000 steps is beyond the limit of 6000",
        no_scenarios,
        case=7,
    ),
    Fault(
        "gen stride 1e9",
        lambda c: _gen(c, c.recipe("stride = 10", "stride = 1000000000")),
        r"recipe\.toml: window: stride = 1000000000 steps is beyond the limit",
        no_scenarios,
        case=7,
    ),
    Fault(
        "gen warmup of years",
        lambda c: _gen(c, c.recipe("warmup_s = 20.0", "warmup_s = 1e9")),
        r"recipe\.toml: a run could simulate up to 1e\+09 s .* more than the limit",
        no_scenarios,
        case=7,
    ),
    Fault(
        "gen recipe is a folder",
        lambda c: _gen(c, c.tmp),
        r": is a folder, not a TOML file",
        no_scenarios,
        case=8,
    ),
    Fault(
        "gen recipe is binary",
        lambda c: _gen(c, c.file("r.toml", bytes(range(256)))),
        r"r\.toml: not a text file",
        no_scenarios,
        case=8,
    ),
    Fault(
        "gen recipe missing",
        lambda c: _gen(c, c.tmp / "nope.toml"),
        r"nope\.toml: file not found",
        no_scenarios,
    ),
    Fault(
        "gen recipe not TOML",
        lambda c: _gen(c, c.file("r.toml", "name = [")),
        r"r\.toml: not valid TOML",
        no_scenarios,
    ),
    # --- generate: networks and SUMO
    Fault(
        "gen broken network file",
        lambda c: _gen(
            c,
            (
                c.file("broken.net.xml", "<net><edge id='a'><lane id='a_0' shape='0,0 1"),
                c.recipe('["roundabout", "grid"]', '["broken.net.xml"]'),
            )[1],
        ),
        r"broken\.net\.xml.*not a readable SUMO network",
        no_scenarios,
    ),
    Fault(
        "gen SUMO cannot route",
        lambda c: _gen(
            c, (_disconnected_net(c), c.recipe('["roundabout", "grid"]', '["island.net.xml"]'))[1]
        ),
        r"island\.net\.xml.*(duarouter|randomTrips)",
        no_scenarios,
    ),
    # --- generate: the output folder and the machine
    Fault(
        "gen out under a file",
        lambda c: _gen(c, None, "--out", str(c.file("f", "") / "out"), "--scenarios", "3"),
        r"f/out is not writable",
    ),
    Fault(
        "gen out read-only",
        lambda c: _gen(c, None, "--out", str(c.readonly() / "out"), "--scenarios", "3"),
        r"ro/out is not writable: Read-only file system",
    ),
    Fault(
        "gen out holds other data",
        lambda c: (c.file("out/train/x/y", ""), _gen(c, None, "--scenarios", "3"))[1],
        r"out already holds data not made by this recipe",
    ),
    Fault(
        "gen out from another recipe",
        lambda c: (
            c.file("out/.recipe-digest", "0123\n"),
            c.file("out/.runs/train-00000.parquet", ""),
            _gen(c, None, "--scenarios", "3"),
        )[-1],
        r"out holds a dataset from another recipe/seed",
    ),
    Fault(
        "gen concurrent on one folder",
        _hold_generate_lock,
        r"out is in use by another pctp-sumo generate",
        no_scenarios,
    ),
    Fault("gen workers 0", lambda c: _gen(c, None, "--workers", "0"), r"--workers must be >= 1"),
    Fault("gen scenarios 0", lambda c: _gen(c, None, "--scenarios", "0"), r"--scenarios must be >= 1"),
    Fault(
        "gen ray not installed",
        lambda c: _gen(c, None, "--backend", "ray", "--scenarios", "3"),
        r"pip install 'pctp-sumo\[ray\]'",
        skip="ray is installed" if importlib.util.find_spec("ray") else None,
    ),
    Fault(
        "gen disk full",
        lambda c: (_disk_full_after(c, 2), _gen(c, c.recipe(), "--scenarios", "3"))[1],
        r"output folder .*out: disk full after \d+\.\d MB written \(No space left on device\); "
        r"free some space and rerun the same command to resume",
        disk_full_resumes,
        case=2,
    ),
    # --- train: inputs
    Fault(
        "train no such split",
        lambda c: _train(c, data=c.tmp / "nothing"),
        r"nothing/train: no such split",
        no_run,
    ),
    Fault(
        "train empty split",
        lambda c: (c.file("empty/train/.keep", ""), _train(c, data=c.tmp / "empty"))[1],
        r"empty/train: no scenarios",
        no_run,
    ),
    Fault("train unknown preset", lambda c: _train(c, config="huge"), r"'huge': neither a preset", no_run),
    Fault(
        "train unknown config key",
        lambda c: _train(c, config=c.file("c.toml", "[train]\nepoch = 1")),
        r"c\.toml: unknown key 'epoch' in \[train\]",
        no_run,
    ),
    Fault(
        "train config is a folder",
        lambda c: _train(c, config=c.file("d.toml/x", "").parent),
        r"d\.toml: is a folder",
        no_run,
        case=8,
    ),
    Fault(
        "train config is binary",
        lambda c: _train(c, config=c.file("c.toml", bytes(range(256)))),
        r"c\.toml: not a text file",
        no_run,
        case=8,
    ),
    Fault(
        "train impossible pivot schedule",
        lambda c: _train(c, config=c.file("c.toml", "[model]\npivot_schedule = [1, 7]")),
        r"pivot_schedule \[1, 7\]",
        no_run,
    ),
    Fault(
        "train horizon beyond the data",
        lambda c: _train(c, "--horizon-steps", "80"),
        r"horizon 80 exceeds the 60 recorded",
        no_run,
    ),
    Fault(
        "train bad device",
        lambda c: _train(c, "--device", "tpu"),
        r"--device 'tpu': expected cpu or cuda",
        no_run,
    ),
    Fault(
        "train cuda missing",
        lambda c: _train(c, "--device", "cuda"),
        r"CUDA is not available",
        no_run,
        skip="CUDA is available" if torch.cuda.is_available() else None,
    ),
    Fault(
        "train NaN in positions",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _nan_position))[0]),
        r"val/\w+/scenario_\w+\.parquet: position is NaN or infinite in 1 state",
        no_run,
        case=6,
    ),
    Fault(
        "train inf in velocities",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _inf_velocity))[0]),
        r"scenario_\w+\.parquet: velocity is NaN or infinite",
        no_run,
        case=6,
    ),
    Fault(
        "train positions as strings",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _string_positions))[0]),
        r"scenario_\w+\.parquet: column 'position_x' holds string, not numbers",
        no_run,
        case=5,
    ),
    Fault(
        "train category as strings",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _string_categories))[0]),
        r"scenario_\w+\.parquet: column 'object_category' holds string",
        no_run,
        case=5,
    ),
    Fault(
        "train unknown category number",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _unknown_category))[0]),
        r"scenario_\w+\.parquet: track '1' has object_type 'vehicle' / category 7, not an AV2 value",
        no_run,
    ),
    Fault(
        "train corrupt scenario Parquet",
        lambda c: _train(c, data=_corrupt(c.copy_data(), "parquet")),
        r"scenario_\w+\.parquet: not a readable scenario Parquet file",
        no_run,
    ),
    Fault(
        "train corrupt map JSON",
        lambda c: _train(c, data=_corrupt(c.copy_data(), "json")),
        r"log_map_archive_\w+\.json: not valid JSON",
        no_run,
    ),
    # --- train: scenario tables that are AV2 in form but not in content
    Fault(
        "train duplicated scenario rows",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _duplicated_rows))[0]),
        r"scenario_\w+\.parquet: 3 duplicated \(track, timestep\) state\(s\) \(first: track ",
        no_run,
    ),
    Fault(
        "train two tracks sharing a track_id",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _shared_track_id))[0]),
        r"scenario_\w+\.parquet: track '\w+' has more than one object_(type|category) \(two tracks share",
        no_run,
    ),
    Fault(
        "train float timesteps",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _float_timesteps))[0]),
        r"scenario_\w+\.parquet: timestep 0\.5 is not a whole number",
        no_run,
    ),
    Fault(
        "train positions of 1e300",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _huge_position))[0]),
        r"scenario_\w+\.parquet: position beyond 1e\+07 m from the origin in 1 state\(s\)",
        no_run,
    ),
    Fault(
        "train num_timestamps of 1e12",
        lambda c: _train(c, data=(d := c.copy_data(), _edit_scenario(d, _huge_num_timestamps))[0]),
        r"scenario_\w+\.parquet: num_timestamps must be one whole number in \[1, 6000\]",
        no_run,
    ),
    # --- train: the run folder
    Fault(
        "train out is a file",
        lambda c: _train(c, out=c.file("f", "")),
        r"run folder .*/f is not a folder",
        case=4,
    ),
    Fault(
        "train out under a file",
        lambda c: _train(c, out=c.file("f", "") / "run"),
        r"run folder .*f/run is not a folder \(.*/f is a file\)",
        case=4,
    ),
    Fault(
        "train out read-only",
        lambda c: _train(c, out=c.readonly() / "run"),
        r"run folder .*ro/run is not writable: Read-only file system",
        case=4,
    ),
    Fault(
        "train existing run without --resume",
        lambda c: _train(c, out=c.copy_run(c.world.pctp)),
        r"run folder already has checkpoints; pass --resume",
        run_unchanged,
    ),
    Fault(
        "train resume with nothing", lambda c: _train(c, "--resume"), r"last\.pt: nothing to resume", no_run
    ),
    Fault(
        "train resume other horizon",
        lambda c: _train(c, "--resume", "--horizon-steps", "30", out=c.copy_run(c.world.pctp), config=None),
        r"config\.json: --resume with horizon 30, the run has 60",
        run_unchanged,
    ),
    Fault(
        "train resume other config",
        lambda c: _train(c, "--resume", out=c.copy_run(c.world.pctp), config="small"),
        r"config\.json: --resume with a --config that differs from the run's \(model\.",
        run_unchanged,
        case=9,
    ),
    Fault(
        "train resume changed dataset",
        lambda c: _train(c, "--resume", data=_moved_run_data(c), config=None),
        r"config\.json: the dataset in .* changed since this run started",
        run_unchanged,
    ),
    Fault(
        "train NaN loss before any checkpoint",
        lambda c: (_nan_loss_at_first_step(c), _train(c))[1],
        r"loss is not finite at epoch 1, step 1 .*no checkpoint was written yet",
        nan_loss_claims_nothing,
        case=6,
    ),
    Fault(
        "train diverging learning rate",
        lambda c: _train(c, config=c.file("c.toml", 'preset = "tiny"\n[train]\nepochs = 1\nlr = 1e30')),
        r"run: (val predictions \(training diverged\?\): \d+ rows have NaN/inf|loss is not finite)",
        nan_loss_claims_nothing,
    ),
    # --- command-line overrides (--set and the shortcuts), checked as the TOML is
    Fault(
        "train --set unknown key",
        lambda c: _train(c, "--set", "train.epoch=2"),
        r"--set train\.epoch=2: unknown key 'epoch' in \[train\]; known keys: .*epochs",
        no_run,
    ),
    Fault(
        "train --set bad value",
        lambda c: _train(c, "--set", "train.epochs=two"),
        r"--set train\.epochs=two: train\.epochs must be an integer, got 'two'",
        no_run,
    ),
    Fault(
        "train --set out of range",
        lambda c: _train(c, "--set", "train.batch_size=0"),
        r"--set train\.batch_size=0: train\.batch_size must be at least 1",
        no_run,
    ),
    Fault(
        "train --set unknown section",
        lambda c: _train(c, "--set", "optim.lr=1"),
        r"--set optim\.lr=1: unknown key 'optim'; known keys: model, preset, train",
        no_run,
    ),
    Fault(
        "train --set without =",
        lambda c: _train(c, "--set", "train.epochs"),
        r"--set train\.epochs: expected section\.key=value",
        no_run,
    ),
    Fault(
        "train --method unknown",
        lambda c: _train(c, "--method", "transformer"),
        r"--set model\.method=transformer: model\.method = 'transformer' is not one of 'pctp'",
        no_run,
    ),
    Fault(
        "train resume --set of a model setting",
        lambda c: _train(
            c, "--resume", "--set", "model.dropout=0.5", out=c.copy_run(c.world.pctp), config=None
        ),
        r"config\.json: --resume with settings that differ from the run's \(model\.dropout 0\.0 → 0\.5\)",
        run_unchanged,
    ),
    Fault(
        "eval --set of a model setting",
        lambda c: ["eval", "--run", str(c.world.pctp), "--set", "model.hidden_dim=8"],
        r"--set model\.hidden_dim=8: eval scores the trained model as it is; only train\.val_batch_size",
        no_metrics,
    ),
    Fault(
        "eval --set unknown key",
        lambda c: ["eval", "--run", str(c.world.pctp), "--set", "train.val_batchsize=8"],
        r"--set train\.val_batchsize=8: unknown key 'val_batchsize' in \[train\]",
        no_metrics,
    ),
    Fault(
        "sweep --set unknown train key",
        lambda c: ["sweep", str(_sweep_spec(c, 'methods = ["cv"]')), "--set", "train.epoch=1"],
        r"--set train\.epoch=1: unknown key 'epoch' in \[train\]",
    ),
    Fault(
        "sweep --set bad spec value",
        lambda c: ["sweep", str(_sweep_spec(c, 'methods = ["cv"]')), "--set", "seeds=3"],
        r"--set seeds=3: seeds must be a list, got 3",
    ),
    Fault(
        "sweep --lr of the wrong type",
        lambda c: ["sweep", str(_sweep_spec(c, 'methods = ["cv"]')), "--set", "train.lr=fast"],
        r"--set train\.lr=fast: train\.lr must be a number, got 'fast'",
    ),
    Fault(
        "sweep spec name unknown",
        lambda c: ["sweep", "no_such_spec"],
        r"unknown sweep spec 'no_such_spec'; shipped: .*smoke",
    ),
    # --- eval
    Fault(
        "eval no such run",
        lambda c: ["eval", "--run", str(c.tmp / "nowhere")],
        r"nowhere: no such run folder",
        no_metrics,
    ),
    Fault(
        "eval run without checkpoint",
        lambda c: ["eval", "--run", str(c.file("run/config.json", "{}").parent)],
        r"run: no checkpoint \(expected checkpoints/best\.pt\)",
        no_metrics,
    ),
    Fault(
        "eval garbage config.json",
        lambda c: ["eval", "--run", str(_with_config(c, bytes(range(200, 256)) * 4))],
        r"config\.json: not a text file",
        no_metrics,
        case=8,
    ),
    Fault(
        "eval config.json not JSON",
        lambda c: ["eval", "--run", str(_with_config(c, b"{'model': 1"))],
        r"config\.json: not valid JSON",
        no_metrics,
        case=8,
    ),
    Fault(
        "eval config.json a list",
        lambda c: ["eval", "--run", str(_with_config(c, b"[1, 2]"))],
        r"config\.json: must hold a JSON object, got list",
        no_metrics,
        case=8,
    ),
    Fault(
        "eval config.json without horizon",
        lambda c: [
            "eval",
            "--run",
            str(_with_config(c, lambda d: {k: v for k, v in d.items() if k != "horizon"})),
        ],
        r"config\.json: missing key 'horizon'",
        no_metrics,
        case=8,
    ),
    Fault(
        "eval edited hidden_dim",
        lambda c: [
            "eval",
            "--run",
            str(_with_config(c, lambda d: {**d, "model": {**d["model"], "hidden_dim": 48}})),
        ],
        r"best\.pt: weights do not fit the pctp model of .*config\.json .* of another shape; e\.g\. ",
        no_metrics,
        case=3,
    ),
    Fault(
        "eval checkpoint of another method",
        lambda c: ["eval", "--run", str(_foreign_checkpoint(c))],
        r"best\.pt: weights do not fit the pctp model .*\d+ missing",
        no_metrics,
        case=3,
    ),
    Fault(
        "eval truncated checkpoint",
        lambda c: ["eval", "--run", str(_truncated_checkpoint(c))],
        r"best\.pt: not a readable checkpoint",
        no_metrics,
    ),
    Fault(
        "eval --out not a table",
        lambda c: ["eval", "--run", str(c.world.cv), "--out", str(c.tmp / "m.txt")],
        r"m\.txt: metrics file must end in \.csv or \.parquet",
        no_metrics,
    ),
    Fault(
        "eval --out a folder",
        lambda c: ["eval", "--run", str(c.world.cv), "--out", str(c.file("d/x", "").parent)],
        r"--out .*/d is a folder",
        no_metrics,
        case=4,
    ),
    Fault(
        "eval --out under a file",
        lambda c: ["eval", "--run", str(c.world.cv), "--out", str(c.file("f", "") / "m.csv")],
        r"folder of metrics file 'm\.csv', .*/f is not a folder",
        no_metrics,
        case=4,
    ),
    Fault(
        "eval --out read-only",
        lambda c: ["eval", "--run", str(c.world.cv), "--out", str(c.readonly() / "m.csv")],
        r"ro is not writable: Read-only file system",
        no_metrics,
        case=4,
    ),
    Fault(
        "eval split missing",
        lambda c: ["eval", "--run", str(c.world.cv), "--split", "test", "--out", str(c.tmp / "m.csv")],
        r"data/test: no such split folder",
        no_metrics,
    ),
    # --- viz
    Fault(
        "viz not a scenario folder",
        lambda c: ["viz", str(c.tmp), "--out", str(c.tmp / "a.png")],
        r"scenario_\w+\.parquet: missing; SCENARIO_DIR must be",
        no_png,
    ),
    Fault(
        "viz checkpoint of another method",
        lambda c: [
            "viz",
            str(c.scenario_dir()),
            "--run",
            str(_foreign_checkpoint(c)),
            "--out",
            str(c.tmp / "a.png"),
        ],
        r"best\.pt: weights do not fit the pctp model",
        no_png,
        case=3,
    ),
    Fault(
        "viz edited config.json",
        lambda c: [
            "viz",
            str(c.scenario_dir()),
            "--run",
            str(_with_config(c, lambda d: {**d, "model": {**d["model"], "hidden_dim": 48}})),
            "--out",
            str(c.tmp / "a.png"),
        ],
        r"weights do not fit",
        no_png,
        case=3,
    ),
    Fault(
        "viz --out a folder",
        lambda c: ["viz", str(c.scenario_dir()), "--out", str(c.file("d/x", "").parent)],
        r"picture .*/d is a folder; give a file path",
        no_png,
        case=4,
    ),
    Fault(
        "viz --out under a file",
        lambda c: ["viz", str(c.scenario_dir()), "--out", str(c.file("f", "") / "a.png")],
        r"folder of picture 'a\.png', .*/f is not a folder",
        no_png,
        case=4,
    ),
    Fault(
        "viz --out read-only",
        lambda c: ["viz", str(c.scenario_dir()), "--out", str(c.readonly() / "a.png")],
        r"ro is not writable: Read-only file system",
        no_png,
        case=4,
    ),
    Fault(
        "viz --out not a PNG",
        lambda c: ["viz", str(c.scenario_dir()), "--out", str(c.tmp / "a.jpg")],
        r"a\.jpg: must be a \.png file path",
        no_png,
    ),
    Fault(
        "viz NaN in the scenario",
        lambda c: [
            "viz",
            str((d := c.copy_data(), _edit_scenario(d, _nan_position))[1].parent),
            "--out",
            str(c.tmp / "a.png"),
        ],
        r"scenario_\w+\.parquet: position is NaN or infinite",
        no_png,
        case=6,
    ),
    Fault(
        "viz positions as strings",
        lambda c: [
            "viz",
            str((d := c.copy_data(), _edit_scenario(d, _string_positions))[1].parent),
            "--out",
            str(c.tmp / "a.png"),
        ],
        r"scenario_\w+\.parquet: column 'position_x' holds string",
        no_png,
        case=5,
    ),
    # --- sweep
    Fault(
        "sweep unknown spec key",
        lambda c: ["sweep", str(c.file("spec.toml", 'titel = "x"\n[data]\npath = "d"'))],
        r"spec\.toml: unknown key 'titel'",
    ),
    Fault(
        "sweep spec is binary",
        lambda c: ["sweep", str(c.file("spec.toml", bytes(range(256))))],
        r"spec\.toml: not a text file",
        case=8,
    ),
    Fault(
        "sweep no dataset and no recipe",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]', data=c.tmp / "none")),
            "--out",
            str(c.tmp / "r"),
        ],
        r"spec\.toml: data\.path = .*none has no dataset and no data\.recipe",
    ),
    Fault(
        "sweep horizon beyond the data",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]', horizons="[9]")),
            "--out",
            str(c.tmp / "r"),
        ],
        r"longest horizon \(90 steps\) exceeds the 60 future steps",
    ),
    Fault(
        "sweep --report-only with nothing finished",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]')),
            "--report-only",
            "--out",
            str(c.tmp / "r"),
        ],
        r"cells: no finished cells to report on",
    ),
    Fault(
        "sweep --report-only with a damaged cell",
        lambda c: [
            "sweep",
            str(
                (
                    _sweep_spec(c, 'methods = ["cv"]'),
                    c.file("cells/h030-cv-seed0/metrics.json", '{"by_cut": '),
                )[0]
            ),
            "--report-only",
            "--out",
            str(c.tmp / "r"),
        ],
        r"cells/h030-cv-seed0/metrics\.json: unreadable \(JSONDecodeError\); delete it to redo that cell",
    ),
    Fault(
        "sweep where no pctp cell finishes",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["pctp", "cv"]\n[train]\nepochs = 1\nlr = 1e30')),
            "--quiet",
            "--out",
            str(c.tmp / "report"),
        ],
        r"spec\.toml: 1 of 2 cells failed \(first: h030-pctp-s1_2_6-seed0: "
        r".*(loss is not finite|training diverged)",
        report_written,
        case=1,
    ),
    Fault(
        "sweep without pctp in methods",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["mlp", "cv"]\n[train]\nepochs = 1')),
            "--quiet",
            "--out",
            str(c.tmp / "report"),
        ],
        "",
        report_written,
        case=1,
        rc=0,
    ),
    # --- sweep: outputs checked first, damaged logs and rows
    Fault(
        "sweep --out under a file",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]')),
            "--out",
            str(c.file("f", "") / "report"),
        ],
        r"report folder .*f/report is not a folder",
        lambda c: not (c.tmp / "cells").exists(),
    ),
    Fault(
        "sweep with a damaged sweep_log.json",
        lambda c: (c.file("cells/sweep_log.json", '{"invocations": [{"started": '), _cv_sweep(c))[1],
        "",
        lambda c: "was unreadable" in (c.tmp / "report" / "report.md").read_text(),
        rc=0,
    ),
    Fault(
        "sweep --report-only with a garbage rows.parquet",
        lambda c: (
            _after(_cv_sweep(c), 0)
            or (
                c.file("cells/h030-cv-seed0/rows.parquet", b"PAR1 garbage PAR1"),
                _cv_sweep(c, "--report-only", out="r2"),
            )[1]
        ),
        r"cells/h030-cv-seed0/rows\.parquet: unreadable \(\w+\); delete it and the cell's metrics\.json",
        lambda c: not (c.tmp / "r2").exists(),
    ),
    # --- stats: its output folder
    Fault(
        "stats --out the dataset itself",
        lambda c: ["stats", str(c.copy_data()), "--out", str(c.tmp / "data"), "--quiet"],
        r"datasheet folder .*/data holds files this command did not write; give a new or empty folder",
        lambda c: _same_tree(c.world.data, c.tmp / "data"),
    ),
    Fault(
        "stats --out a user's folder",
        lambda c: ["stats", str(c.world.data), "--out", str(c.file("thesis/thesis.tex", "x").parent)],
        r"datasheet folder .*/thesis holds files this command did not write",
        lambda c: (c.tmp / "thesis" / "thesis.tex").read_text() == "x",
    ),
    Fault(
        "stats --out a symbolic link",
        lambda c: [
            "stats",
            str(c.world.data),
            "--out",
            str(_link(c, "sheet", c.file("mine/keep", "x").parent)),
        ],
        r"datasheet folder .*/sheet is a symbolic link",
        lambda c: [p.name for p in (c.tmp / "mine").iterdir()] == ["keep"],
    ),
    Fault(
        "stats rerun over its own datasheet",
        lambda c: _after(_stats(c), 0) or _stats(c),
        "",
        lambda c: {p.name for p in (c.tmp / "sheet").iterdir()} >= {"datasheet.md", "cv_fde.png"},
        rc=0,
    ),
    # --- generate: a failed or finished dataset and the next command
    Fault(
        "gen corrected recipe after a failed run",
        lambda c: (
            _after(_gen(c, c.recipe("density = 1.0", "density = 0.00001"), "--scenarios", "3"), 2)
            or _gen(c, c.recipe(), "--scenarios", "3")
        ),
        "",
        lambda c: (c.tmp / "out" / "manifest.parquet").is_file(),
        rc=0,
    ),
    Fault(
        "gen more scenarios over a finished dataset",
        lambda c: (
            _after(_gen(c, c.recipe(), "--scenarios", "3"), 0) or _gen(c, c.recipe(), "--scenarios", "4")
        ),
        r"out holds a dataset of this recipe with other scenario counts; a dataset cannot grow in place",
        lambda c: len(list((c.tmp / "out").glob("*/*/scenario_*.parquet"))) == 3,
    ),
    # --- numbers that are not numbers, or out of range: refused at load time, naming the setting
    Fault(
        "gen warmup_s NaN",
        lambda c: _gen(c, c.recipe("warmup_s = 20.0", "warmup_s = nan")),
        r"recipe\.toml: warmup_s = nan is not a finite number",
        no_scenarios,
    ),
    Fault(
        "gen density infinite",
        lambda c: _gen(c, c.recipe("density = 1.0", "density = inf")),
        r"recipe\.toml: demand\.density = inf is not a finite number",
        no_scenarios,
    ),
    Fault(
        "gen map_radius NaN",
        lambda c: _gen(c, c.recipe(W, W + "\nmap_radius = nan")),
        r"recipe\.toml: window\.map_radius = nan is not a finite number",
        no_scenarios,
    ),
    Fault(
        "gen huge --seed",
        lambda c: _gen(c, None, "--seed", str(2**70), "--scenarios", "3"),
        r"--seed: seed = \d+ is not a seed in \[0, 4294967295\]",
        no_scenarios,
    ),
    Fault(
        "gen negative recipe seed",
        lambda c: _gen(c, c.recipe("seed = 0", "seed = -1")),
        r"recipe\.toml: seed = -1 is not a seed",
        no_scenarios,
    ),
    Fault(
        "gen --scenarios 1e9",
        lambda c: _gen(c, None, "--scenarios", "1000000000"),
        r"--scenarios 1000000000 is beyond the limit of 2000000",
        no_scenarios,
    ),
    Fault(
        "gen --workers 1e6",
        lambda c: _gen(c, None, "--workers", "1000000", "--scenarios", "3"),
        r"--workers 1000000 is beyond the limit of 1024",
        no_scenarios,
    ),
    Fault(
        "train lr NaN",
        lambda c: _train(c, config=c.file("c.toml", 'preset = "tiny"\n[train]\nlr = nan')),
        r"c\.toml: train\.lr = nan is not a finite number",
        no_run,
    ),
    Fault(
        "train grad_clip NaN",
        lambda c: _train(c, config=c.file("c.toml", 'preset = "tiny"\n[train]\ngrad_clip = nan')),
        r"c\.toml: train\.grad_clip = nan is not a finite number",
        no_run,
    ),
    Fault(
        "train huge --seed",
        lambda c: _train(c, "--seed", str(2**64)),
        r"train\.seed = \d+ is not a seed in \[0, 4294967295\]",
        no_run,
    ),
    Fault(
        "train num_history beyond the recorded steps",
        lambda c: _train(c, config=c.file("c.toml", 'preset = "tiny"\n[train]\nnum_history = 500')),
        r"num_history = 500 steps leaves no future of its 110 recorded steps",
        no_run,
    ),
    Fault(
        "sweep horizons_s NaN",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]', horizons="[nan]")),
            "--out",
            str(c.tmp / "r"),
        ],
        r"spec\.toml: horizons_s\[0\] = nan is not a finite number",
        lambda c: not (c.tmp / "r").exists() and not (c.tmp / "cells").exists(),
    ),
    Fault(
        "sweep [train] lr infinite",
        lambda c: [
            "sweep",
            str(_sweep_spec(c, 'methods = ["cv"]\n[train]\nlr = inf')),
            "--out",
            str(c.tmp / "r"),
        ],
        r"spec\.toml: train\.lr = inf is not a finite number",
        lambda c: not (c.tmp / "r").exists() and not (c.tmp / "cells").exists(),
    ),
    Fault(
        "sweep negative seed",
        lambda c: ["sweep", str(_sweep_spec(c, 'methods = ["cv"]\nseeds = [-3]')), "--out", str(c.tmp / "r")],
        r"spec\.toml: seeds = -3 is not a seed",
        lambda c: not (c.tmp / "r").exists() and not (c.tmp / "cells").exists(),
    ),
    # --- train: two writers, foreign checkpoints, full disks
    Fault(
        "train concurrent on one run folder",
        lambda c: _hold_lock(c.tmp / "run") or _train(c),
        r"run folder .*run is in use by another pctp-sumo train",
        no_run,
    ),
    Fault(
        "train resume a last.pt of another run",
        lambda c: _train(c, "--resume", out=_foreign_last(c), config=None),
        r"last\.pt: a checkpoint of another run \(run id \w+, config\.json has \w+\)",
        run_unchanged,
    ),
    Fault(
        "train disk full on a checkpoint",
        lambda c: _disk_full_on_pt(c, after=2) or _train(c),
        r"checkpoints: disk full while writing epoch 2's checkpoint \(No space left on device\); "
        r"the checkpoints written before are kept: free some space and rerun with --resume",
        lambda c: _resumes_to_two_epochs(c),
    ),
    Fault(
        "train disk full in the feature cache",
        lambda c: _disk_full_in_cache(c) or _train(c, data=c.copy_data()),
        r"cache.*: disk full while building the feature cache of .*data/train \(No space left on device\); "
        r"free some space",
        lambda c: no_run(c) and not list((c.tmp / "cache").rglob("*.bin")),
    ),
    # --- the shared cache never runs code
    Fault(
        "gen map cache replaced by a pickle",
        lambda c: _poisoned_map_cache(c),
        r"f/out is not writable",
        lambda c: not (c.tmp / "pwned").exists(),
    ),
    # --- links and empty paths: nothing written outside the output folder
    Fault(
        "gen staging is a symbolic link",
        lambda c: (
            c.file("outside/precious/keep", "x"),
            (c.tmp / "out").mkdir(),
            _link(c, "out/.staging", c.tmp / "outside"),
            _gen(c, None, "--scenarios", "3"),
        )[-1],
        r"output folder .*out: .*out/\.staging is a symbolic link",
        lambda c: (c.tmp / "outside" / "precious" / "keep").read_text() == "x" and no_scenarios(c),
    ),
    Fault(
        "gen --out empty",
        lambda c: ["generate", "--quiet", "--out", "", "--scenarios", "1"],
        r"argument --out: empty path",
        lambda c: _nothing_in_cwd(c),
    ),
    Fault(
        "train --out empty",
        lambda c: ["train", "--quiet", "--data", str(c.world.data), "--out", "", "--config", "tiny"],
        r"argument --out: empty path",
        lambda c: _nothing_in_cwd(c),
    ),
    Fault(
        "gen empty PCTP_SUMO_CACHE",
        lambda c: (c.monkeypatch.setenv("PCTP_SUMO_CACHE", ""), _gen(c, None, "--scenarios", "1"))[1],
        r"PCTP_SUMO_CACHE is set but empty",
        lambda c: _nothing_in_cwd(c),
    ),
]


class _Payload:
    """A pickle that makes a folder when loaded: what a replaced cache file could do instead."""

    def __init__(self, where: Path) -> None:
        self.where = where

    def __reduce__(self) -> tuple:
        return (os.mkdir, (str(self.where),))


def _poisoned_map_cache(c: Ctx) -> list[str]:
    """Fill the map cache (a generate that fails after parsing its networks), replace every entry with
    a pickle payload, and return the same command for the row to run again."""
    from pctp_sumo.generation import job

    argv = _gen(c, None, "--out", str(c.file("f", "") / "out"), "--scenarios", "3")
    assert main(argv) == 2
    entries = list((c.tmp / "cache" / "maps").iterdir())
    assert entries
    for entry in entries:
        entry.write_bytes(pickle.dumps(_Payload(c.tmp / "pwned")))
    job.network_map.cache_clear()
    return argv


def _after(argv: list[str], rc: int) -> None:
    """Run an earlier command of a row (which must exit with ``rc``)."""
    assert main(argv) == rc, argv


def _hold_lock(folder: Path) -> None:
    """Hold ``folder/.lock`` as a running command does (released by the row's teardown)."""
    folder.mkdir(parents=True, exist_ok=True)
    held = open(folder / ".lock", "w")  # noqa: SIM115 (closed by the row's teardown)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
    _UNDO.append(held.close)


def _foreign_last(c: Ctx) -> Path:
    """A copy of the pctp run whose last.pt comes from another run of the same config."""
    from pctp_sumo.training import train

    other = train(c.world.data, {"preset": "tiny", "train": {"epochs": 1}}, c.tmp / "other", progress=False)
    run = c.copy_run(c.world.pctp)
    shutil.copy(other / "checkpoints" / "last.pt", run / "checkpoints" / "last.pt")
    return run


def _disk_full_on_pt(c: Ctx, after: int) -> None:
    """Let ``after`` checkpoint files be written, then fail every further one as a full disk does."""
    from pctp_sumo.training import checkpoint

    original, count = checkpoint.atomic_write_bytes, {"pt": 0}

    def write(path: Path, data: bytes) -> None:
        if path.suffix == ".pt":
            count["pt"] += 1
            if count["pt"] > after:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        original(path, data)

    c.monkeypatch.setattr(checkpoint, "atomic_write_bytes", write)


def _resumes_to_two_epochs(c: Ctx) -> bool:
    """With space again, --resume finishes the run: log.csv holds both epochs of the tiny preset."""
    c.monkeypatch.undo()
    c.monkeypatch.setenv("PCTP_SUMO_CACHE", str(c.tmp / "cache"))
    assert main(_train(c, "--resume", config=None)) == 0
    return len((c.tmp / "run" / "log.csv").read_text().strip().splitlines()) == 3


def _disk_full_in_cache(c: Ctx) -> None:
    """Fail the feature cache's writes as a full disk does."""
    from pctp_sumo.data import cache

    def full(folder: Path, *args: object) -> None:
        (folder / "loc.bin").write_bytes(b"partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(folder / "loc.bin"))

    c.monkeypatch.setattr(cache, "_write", full)


def _cv_sweep(c: Ctx, *extra: str, out: str = "report") -> list[str]:
    """A sweep of the cv cell alone (nothing to fit: seconds)."""
    return ["sweep", str(_sweep_spec(c, 'methods = ["cv"]')), "--quiet", "--out", str(c.tmp / out), *extra]


def _stats(c: Ctx) -> list[str]:
    return ["stats", str(c.world.data), "--out", str(c.tmp / "sheet"), "--quiet"]


def _link(c: Ctx, name: str, target: Path) -> Path:
    link = c.tmp / name
    link.symlink_to(target, target_is_directory=True)
    return link


def _same_tree(a: Path, b: Path) -> bool:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    return files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file()) and all(
        (a / f).read_bytes() == (b / f).read_bytes() for f in files
    )


def _nothing_in_cwd(c: Ctx) -> bool:
    """The row's folder (its current folder) holds only what the row itself made."""
    return not [p for p in c.tmp.iterdir() if p.name not in {"cache", "recipe.toml"}]


def _corrupt(data: Path, which: str) -> Path:
    d = sorted((data / "val").iterdir())[0]
    name = f"scenario_{d.name}.parquet" if which == "parquet" else f"log_map_archive_{d.name}.json"
    (d / name).write_bytes(b"PAR1 this is not" if which == "parquet" else b"{")
    return data


def _with_config(c: Ctx, change: bytes | Callable[[dict], dict]) -> Path:
    """A copy of the pctp run with its config.json replaced (bytes) or edited (a function)."""
    run = c.copy_run(c.world.pctp)
    cfg = run / "config.json"
    cfg.write_bytes(
        change if isinstance(change, bytes) else json.dumps(change(json.loads(cfg.read_text()))).encode()
    )
    return run


def _foreign_checkpoint(c: Ctx) -> Path:
    run = c.copy_run(c.world.pctp)
    shutil.copy(c.world.cv / "checkpoints" / "best.pt", run / "checkpoints" / "best.pt")
    return run


def _truncated_checkpoint(c: Ctx) -> Path:
    run = c.copy_run(c.world.pctp)
    best = run / "checkpoints" / "best.pt"
    best.write_bytes(best.read_bytes()[:1000])
    return run


def _moved_run_data(c: Ctx) -> Path:
    """A copy of the pctp run whose dataset (a copy too) gained a scenario since the run started."""
    data = c.copy_data()
    run = c.copy_run(c.world.pctp)
    info = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**info, "data": str(data.resolve())}))
    src = sorted((data / "train").iterdir())[0]
    extra = data / "train" / "train9999"
    extra.mkdir()
    for f in src.iterdir():
        (extra / f.name.replace(src.name, "train9999")).write_bytes(f.read_bytes())
    return data


def _tmp_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if ".tmp" in p.name and "cache" not in p.parts]


@pytest.mark.parametrize("fault", FAULTS, ids=[f.name for f in FAULTS])
def test_fault(fault: Fault, ctx: Ctx, capsys: pytest.CaptureFixture) -> None:
    if fault.skip:
        pytest.skip(fault.skip)
    argv = fault.argv(ctx)
    capsys.readouterr()
    with contextlib.chdir(ctx.tmp):  # a default output path (viz) lands in the row's folder
        rc = main(argv)
    err = capsys.readouterr().err.strip()
    if fault.rc == 0:
        assert rc == 0, err
    else:
        assert rc == 2, err
        lines = err.splitlines()
        assert len(lines) == 1, err
        prefix = f"pctp-sumo {argv[0]}: error: "
        assert lines[0].startswith(prefix), err
        assert re.search(fault.expect, lines[0]), f"{fault.expect!r} not in {lines[0]!r}"
    assert not _tmp_files(ctx.tmp), _tmp_files(ctx.tmp)
    if fault.clean is not None:
        assert fault.clean(ctx), f"{fault.clean.__name__} failed"


def test_every_case_of_the_bad_input_list_has_a_row() -> None:
    assert {f.case for f in FAULTS if f.case} == set(range(1, 10))
    assert len(FAULTS) >= 44
