"""The horizon study's machinery end to end on a tiny SUMO dataset: cells trained side by side on a
process pool, per-agent rows for the paired analysis (the same agents in every cell), learning curves
every ``steps_per_epoch`` steps, an ablation with its own [model] settings, and the report's paired,
convergence and reading sections."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.spec import load_spec

REPO = Path(__file__).resolve().parents[1]

SPEC = """
title = "tiny study"
preset = "tiny"
horizons_s = [3]
methods = ["pctp", "qcnet", "cv"]
seeds = [0, 1]
schedule_horizon = 30
schedule = [1, 3]
ablation_seeds = [0]
split = "test"
workers = 2
runs = "{runs}"

[data]
path = "{data}"
recipe = "{recipe}"

[[ablations]]
name = "reference"
model = {{ trajectory_query = "reference", pivot_reembed = false }}

[train]
epochs = 2
steps_per_epoch = 10
batch_size = 2
threads = 1
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("study")
    spec = root / "study.toml"
    spec.write_text(
        SPEC.format(data=root / "data", recipe=REPO / "datasets" / "tiny.toml", runs=root / "cells")
    )
    assert main(["sweep", str(spec), "--out", str(root / "report"), "--quiet"]) == 0
    return {"spec": spec, "cells": root / "cells", "report": root / "report", "data": root / "data"}


def test_every_cell_scores_the_same_agents(study: dict[str, Path]) -> None:
    n_test = sum(1 for p in (study["data"] / "test").iterdir() if p.is_dir())
    keys = set()
    for cell in sorted(p for p in study["cells"].iterdir() if p.is_dir()):
        rows = pd.read_parquet(cell / "rows.parquet")
        assert rows.groupby("scenario_id")["is_focal"].sum().eq(1).all()  # one focal agent per scene
        assert rows["scenario_id"].nunique() == n_test
        assert rows["run_id"].str.startswith("test-").all() and (rows["window_start"] >= 0).all()
        keys.add(tuple(sorted(zip(rows["scenario_id"], rows["track_id"]))))
    assert len(keys) == 1  # pctp, qcnet, cv and the ablation: identical agents


def test_learning_curve_every_epoch_of_fixed_length(study: dict[str, Path]) -> None:
    # 10 steps per epoch is longer than one pass over the tiny train split at batch 2
    res = json.loads((study["cells"] / "h030-qcnet-seed1" / "metrics.json").read_text())
    assert [p["step"] for p in res["val_curve"]] == [10, 20] and res["steps"] == 20
    assert all(p["val_brier_minFDE_6"] > 0 for p in res["val_curve"])


def test_ablation_model_settings_reach_the_run(study: dict[str, Path]) -> None:
    cfg = json.loads((study["cells"] / "h030-pctp-s1_3-reference-seed0" / "run" / "config.json").read_text())
    assert cfg["model"]["trajectory_query"] == "reference" and cfg["model"]["pivot_reembed"] is False


def test_report_pairs_methods_on_the_same_scenes_and_seeds(study: dict[str, Path]) -> None:
    n_test = sum(1 for p in (study["data"] / "test").iterdir() if p.is_dir())
    paired = pd.read_csv(study["report"] / "paired.csv")
    main_rows = paired[(paired["comparison"] == "pctp vs baseline") & (paired["subset"] == "focal")]
    assert set(main_rows["b"]) == {"qcnet", "cv"}
    assert (main_rows["rows"] == n_test).all() and (main_rows["seeds"] == 2).all()
    assert (main_rows["unit"] == "run").all() and (main_rows["clusters"] >= 1).all()
    assert ((main_rows["ci_low"] <= main_rows["diff"]) & (main_rows["diff"] <= main_rows["ci_high"])).all()
    abl = paired[paired["comparison"] == "ablations"]
    assert set(zip(abl["a"], abl["b"])) >= {("reference", "full"), ("reference", "qcnet")}
    md = (study["report"] / "report.md").read_text()
    for heading in ("## Reading", "paired differences", "## Learning curves and convergence", "## The data"):
        assert heading in md
    assert (study["report"] / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    assert (study["report"] / "datasheet" / "datasheet.md").is_file()
    assert json.loads((study["cells"] / "sweep_log.json").read_text())["invocations"][0]["cells_run"] == 7


def test_report_only_rebuilds_the_report_from_its_archive_without_the_cache(
    study: dict[str, Path], tmp_path: Path, rebuild_report_without_cache: Callable[[Path, Path, Path], int]
) -> None:
    # a fresh clone: the report folder as committed, no cell folders; the rebuilt report is the same
    report = study["report"]
    assert (report / "cell_rows.parquet").stat().st_size > 0 and (report / "cells.json").is_file()
    rows = pd.read_parquet(report / "cell_rows.parquet")
    assert rows["cell"].nunique() == 7 and {"run_id", "window_start"} <= set(rows.columns)
    clone = tmp_path / "report"
    shutil.copytree(report, clone)
    (clone / "report.md").unlink()
    (clone / "paired.csv").unlink()
    assert rebuild_report_without_cache(study["spec"], study["cells"], clone) == 0
    for name in ("report.md", "paired.csv", "gap_change.csv", "cell_rows.parquet", "cells.json"):
        if (report / name).is_file():
            assert (clone / name).read_bytes() == (report / name).read_bytes(), name


@pytest.mark.parametrize(
    ("model", "message"),
    [
        ("{ use_pp = false }", "set by the grid or the switches"),
        ("{ no_such = 1 }", "unknown [model] setting"),
    ],
)
def test_bad_ablation_settings_are_refused(tmp_path: Path, model: str, message: str) -> None:
    text = SPEC.format(data=tmp_path, recipe="x", runs=tmp_path).replace(
        'model = { trajectory_query = "reference", pivot_reembed = false }', f"model = {model}"
    )
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(PctpError, match=message.replace("[", r"\[")):
        load_spec(tmp_path / "s.toml")


@pytest.mark.parametrize(
    ("signum", "to_group", "code", "word"),
    [(signal.SIGINT, True, 130, "interrupted"), (signal.SIGTERM, False, 143, "terminated")],
    ids=["ctrl_c", "sigterm"],
)
def test_a_stopped_pooled_sweep_ends_at_once_with_its_time_logged(
    study: dict[str, Path], tmp_path: Path, signum: int, to_group: bool, code: int, word: str
) -> None:
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) or SIGTERM to the sweep
    alone (``kill PID``, a job scheduler) ends the sweep within seconds with exit 130 / 143 and its
    time logged; no running cell is recorded as failed or done, and no queued cell starts (the pool
    used to wait for every queued cell; SIGTERM used to kill the sweep before it logged its time)."""
    long = SPEC.replace("epochs = 2", "epochs = 1000").replace("seeds = [0, 1]", "seeds = [0, 1, 2]")
    spec = tmp_path / "long.toml"
    runs = tmp_path / "cells"
    spec.write_text(long.format(data=study["data"], recipe=REPO / "datasets" / "tiny.toml", runs=runs))
    # A terminal's Ctrl-C reaches a process with SIGINT's default handling; this test itself may run
    # as a background job (``cmd &`` in a script), which starts with SIGINT ignored and would pass
    # that on to the sweep, so the child restores the default first.
    proc = subprocess.Popen(
        [sys.executable, "-m", "pctp_sumo", "sweep", str(spec), "--out", str(tmp_path / "report")],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while len(list(runs.glob("*/run/log.csv"))) < 2:  # both workers past their first steps
            assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read()
            time.sleep(0.5)
        started = {p.parents[1].name for p in runs.glob("*/run")}
        (os.killpg if to_group else os.kill)(proc.pid, signum)
        out, _ = proc.communicate(timeout=60)
    finally:  # the whole group, so that a failure leaves no worker behind (the sweep may be gone)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == code, out
    assert word in out and "failed" not in out
    assert {p.parents[1].name for p in runs.glob("*/run")} == started  # nothing queued was started
    assert not list(runs.glob("*/metrics.json"))
    assert json.loads((runs / "sweep_log.json").read_text())["invocations"][0]["cells_run"] == 0


def test_gap_change_across_horizons_is_paired_and_read() -> None:
    # PCTP 10 % behind QCNet-style at 3 s and 10 % ahead at 6 s on every focal agent: the gap moves
    # by exactly -20 points, and the reading calls it a gain that grows with the horizon
    from pctp_sumo.sweep.paired_report import (
        PAIRED_METRICS,
        _gap_change_section,
        gap_change_table,
        paired_table,
        reading,
    )

    def frame(scale: float, h: float) -> pd.DataFrame:
        recs = [
            {
                "seed": s,
                "scenario_id": f"c{c}",
                "run_id": f"r{c}",
                "window_start": 0,
                "track_id": "1",
                "is_focal": True,
                "focal_behaviour": "straight",
            }
            | {m: scale * h * (1 + c % 3) for m in PAIRED_METRICS}
            for s in range(2)
            for c in range(24)
        ]
        return pd.DataFrame(recs)

    rows = {("methods", "pctp", 3.0): frame(1.1, 3.0), ("methods", "qcnet", 3.0): frame(1.0, 3.0)}
    rows |= {("methods", "pctp", 6.0): frame(0.9, 6.0), ("methods", "qcnet", 6.0): frame(1.0, 6.0)}
    gaps = gap_change_table(rows)
    brier = gaps[gaps["metric"] == "brier_minFDE_6"].iloc[0]
    assert (brier["near_s"], brier["far_s"], brier["rows"], brier["seeds"]) == (3.0, 6.0, 24, 2)
    assert brier["change"] == pytest.approx(-20.0) and brier["ci_high"] == pytest.approx(-20.0)
    assert "| 3 s → 6 s | qcnet | 24 × 24 runs × 2 |" in "\n".join(_gap_change_section(gaps))
    lines = reading(paired_table(rows, "[1, 3]"), gaps)
    assert lines[0].startswith("At 3 s") and "QCNet-style decoder has the lower error" in lines[0]
    assert "PCTP has the lower error" in lines[1]
    assert "a change of -20.0 points [-20.0, -20.0]" in lines[-1]
    assert "PCTP gains on the QCNet-style decoder as the horizon grows" in lines[-1]


def test_nothing_is_called_without_enough_runs_or_with_scene_rows() -> None:
    # PCTP 10 % ahead on every agent of 2 seeds: significant with 24 runs, not with 10 runs (under
    # the minimum) nor with rows that do not name their runs (scenes are not independent units)
    from pctp_sumo.sweep.paired_report import PAIRED_METRICS, paired_table, reading

    def frame(scale: float, scenes: int, runs: bool) -> pd.DataFrame:
        recs = [
            {
                "seed": s,
                "scenario_id": f"c{c}",
                "track_id": "1",
                "is_focal": True,
                "focal_behaviour": "straight",
            }
            | ({"run_id": f"r{c}", "window_start": 0} if runs else {})
            | {m: scale * (1 + c % 3 + 0.1 * s) for m in PAIRED_METRICS}
            for s in range(2)
            for c in range(scenes)
        ]
        return pd.DataFrame(recs)

    for scenes, runs, called in ((24, True, True), (10, True, False), (24, False, False)):
        rows = {
            ("methods", "pctp", 6.0): frame(0.9, scenes, runs),
            ("methods", "qcnet", 6.0): frame(1.0, scenes, runs),
        }
        line = reading(paired_table(rows, "[1, 2, 6]"))[0]
        assert ("PCTP has the lower error" in line) is called, line
        assert called or "not called" in line


def test_schedule_and_ablation_readings_call_only_what_the_cis_exclude() -> None:
    # At 12 s, [1] is 10 % below [1, 2, 6] on every agent, [1, 2] is 10 % above on half the scenes
    # and 10 % below on the other half (a zero mean difference), and the ablation pp is 20 % above
    # the full model and QCNet-style alike; the reading sorts each family's variants by its CIs
    from pctp_sumo.sweep.paired_report import PAIRED_METRICS, paired_table, reading

    def frame(scale_of) -> pd.DataFrame:
        agent = {"track_id": "1", "is_focal": True, "focal_behaviour": "straight", "window_start": 0}
        recs = [
            {"seed": s, "scenario_id": f"c{c}", "run_id": f"r{c // 2}", **agent}
            | {m: scale_of(c) * 10.0 * (1 + c % 3) for m in PAIRED_METRICS}
            for s in range(2)
            for c in range(48)
        ]
        return pd.DataFrame(recs)

    same = frame(lambda c: 1.0)
    rows = {("methods", "pctp", 12.0): same, ("methods", "qcnet", 12.0): same}
    rows |= {("schedules", "[1, 2, 6]", 12.0): same, ("schedules", "[1]", 12.0): frame(lambda c: 0.9)}
    rows |= {("schedules", "[1, 2]", 12.0): frame(lambda c: 1.1 if c % 2 else 0.9)}
    rows |= {("ablations", "full", 12.0): same, ("ablations", "pp", 12.0): frame(lambda c: 1.2)}
    lines = reading(paired_table(rows, "[1, 2, 6]"))
    sched = next(x for x in lines if x.startswith("Schedules at 12 s against `[1, 2, 6]`"))
    assert "lower error: `[1]` -10.0 % [-10.0, -10.0]" in sched
    assert "not resolved: `[1, 2]`" in sched and "higher error" not in sched
    abl = [x for x in lines if x.startswith("Ablations at 12 s")]
    assert len(abl) == 2 and all("higher error: `pp` +20.0 % [+20.0, +20.0]" in x for x in abl)


def test_compare_sweeps_pairs_two_sweeps_cells(study: dict[str, Path], tmp_path: Path) -> None:
    # the same cells read as a second sweep: a method against itself differs by exactly 0 %
    twin = tmp_path / "twin.toml"
    twin.write_text(study["spec"].read_text())
    out = subprocess.run(
        [sys.executable, str(REPO / "eval" / "compare_sweeps.py"), str(study["spec"]), str(twin)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    lines = [" ".join(line.split()) for line in out.splitlines()]
    assert "== horizon 30 steps, seeds [0, 1]" in lines
    same = [line for line in lines if line.startswith("study pctp vs twin pctp")]
    assert len(same) == 2 and all(line.endswith("+0.0 % [ +0.0, +0.0]") for line in same)
    rival = [line for line in lines if line.startswith("study pctp vs study qcnet")]
    assert len(rival) == 2 and not any(line.endswith("+0.0 % [ +0.0, +0.0]") for line in rival)
    assert sum(line.startswith("1 s min-over-modes error") for line in lines) == 4
