"""End to end on a real (tiny) SUMO dataset: one sweep command trains and evaluates every cell, a rerun
skips them, `eval` reproduces a cell's numbers and writes a submission av2 reads, `viz` draws a PNG."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest
import torch

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.submission import read_submission

REPO = Path(__file__).resolve().parents[1]

SPEC = """
title = "tiny end-to-end sweep"
preset = "tiny"
horizons_s = [3, 6]
methods = ["pctp", "cv"]
schedules = [[1]]
schedule_horizons_s = [6]
seeds = [0]
runs = "{runs}"

[data]
path = "{data}"
recipe = "{recipe}"

[train]
epochs = 1
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("e2e")
    data = root / "data"
    spec = root / "tiny_sweep.toml"
    spec.write_text(SPEC.format(data=data, recipe=REPO / "datasets" / "tiny.toml", runs=root / "cells"))
    assert main(["sweep", str(spec), "--out", str(root / "report"), "--quiet"]) == 0
    return {"root": root, "data": data, "spec": spec, "report": root / "report", "cells": root / "cells"}


def test_sweep_writes_a_report_with_every_cell(swept: dict[str, Path]) -> None:
    report = swept["report"]
    cells = sorted(p.name for p in swept["cells"].iterdir() if p.is_dir())
    assert cells == [
        "h030-cv-seed0",
        "h030-pctp-s1_2_6-seed0",
        "h060-cv-seed0",
        "h060-pctp-s1-seed0",
        "h060-pctp-s1_2_6-seed0",
    ]
    md = (report / "report.md").read_text()
    assert "5 of 5 cells finished" in md and "Pivot schedule ablation" in md
    for png in ("metric_vs_horizon.png", "gain_vs_horizon.png", "schedules.png", "metric_vs_cut.png"):
        assert (report / png).read_bytes()[:4] == b"\x89PNG"
    res = json.loads((swept["cells"] / "h030-pctp-s1_2_6-seed0" / "metrics.json").read_text())
    assert list(res["by_horizon_s"]) == ["1", "2", "3"] and res["rows"] == 4 and res["horizon_steps"] == 30
    # the scored rows' per-step errors, one per 0.1 s step of the horizon
    steps = res["step_diagnostics"]
    assert len(steps["t_s"]) == len(steps["min_over_modes_m"]) == 30 and steps["rows"][0] == 4


def test_rerun_skips_finished_cells(swept: dict[str, Path], capsys: pytest.CaptureFixture) -> None:
    done = swept["cells"] / "h060-cv-seed0" / "metrics.json"
    before = done.stat().st_mtime_ns
    assert main(["sweep", str(swept["spec"]), "--out", str(swept["report"])]) == 0
    out = capsys.readouterr().out
    assert out.count(": done") == 5 and "running" not in out
    assert done.stat().st_mtime_ns == before


def test_eval_reproduces_the_cell_and_writes_a_submission(swept: dict[str, Path], tmp_path: Path) -> None:
    cell = swept["cells"] / "h060-pctp-s1_2_6-seed0"
    out = tmp_path / "m.csv"
    assert main(["eval", "--run", str(cell / "run"), "--out", str(out)]) == 0
    payload = json.loads(out.with_suffix(".json").read_text())
    cell_metrics = json.loads((cell / "metrics.json").read_text())["by_horizon_s"]["6"]
    assert payload["metrics"]["minFDE_6"] == pytest.approx(cell_metrics["minFDE_6"], abs=1e-9)
    for name in ("by_behaviour", "by_object_type"):  # each breakdown partitions the focal agents
        assert sum(g["count"] for g in payload[name].values()) == payload["metrics"]["count"] == 4
    sub = read_submission(tmp_path / "m.submission.parquet")
    assert sub.loc.shape == (4, 6, 60, 2)
    from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

    with pytest.warns():  # av2 0.3.6's own pandas deprecation warning
        assert len(ChallengeSubmission.from_parquet(tmp_path / "m.submission.parquet").predictions) == 4


def test_viz_draws_the_scenario_with_predictions(swept: dict[str, Path], tmp_path: Path) -> None:
    scenario = sorted((swept["data"] / "val").iterdir())[0]
    run = swept["cells"] / "h060-pctp-s1_2_6-seed0" / "run"
    out = tmp_path / "v.png"
    assert main(["viz", str(scenario), "--run", str(run), "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 20_000
    bare = tmp_path / "bare.png"  # the scenario alone, no run
    assert main(["viz", str(scenario), "--out", str(bare)]) == 0
    assert bare.read_bytes()[:4] == b"\x89PNG" and bare.stat().st_size < out.stat().st_size
    with pytest.raises(PctpError, match="SCENARIO_DIR"):
        from pctp_sumo.evaluation import visualize

        visualize(swept["data"] / "val", out=tmp_path / "x.png")


def test_spec_with_too_long_horizon_is_refused(swept: dict[str, Path], tmp_path: Path) -> None:
    spec = tmp_path / "long.toml"
    spec.write_text(swept["spec"].read_text().replace("horizons_s = [3, 6]", "horizons_s = [6, 12]"))
    with pytest.raises(PctpError, match="exceeds the 60 future steps"):
        from pctp_sumo.sweep import run_sweep

        run_sweep(spec, out=tmp_path / "r", progress=False)


def test_existing_dataset_is_not_regenerated(swept: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    import pctp_sumo.generation
    from pctp_sumo.sweep.run import ensure_data, load_spec

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("generate called for a dataset that exists")

    monkeypatch.setattr(pctp_sumo.generation, "generate", refuse)
    assert ensure_data(load_spec(swept["spec"]), swept["spec"], progress=False) == swept["data"]


def test_a_changed_default_is_not_silently_reused(
    swept: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The spec is unchanged, so every cell's settings.json still matches; the preset's default is not
    what the cells were trained with, and their run's config.json says so."""
    import dataclasses

    from pctp_sumo.sweep import run_sweep
    from pctp_sumo.training.config import TRAIN_PRESETS

    tiny = TRAIN_PRESETS["tiny"]
    monkeypatch.setitem(
        TRAIN_PRESETS, "tiny", dataclasses.replace(tiny, weight_decay=tiny.weight_decay + 0.5)
    )
    for workers in (1, 2):  # cells run one by one here, or finished cells checked beside a pool
        spec = tmp_path / f"workers{workers}.toml"
        spec.write_text(f"workers = {workers}\n" + swept["spec"].read_text())
        with pytest.raises(PctpError, match=r"5 of 5 cells failed .*made with other settings than the cell"):
            run_sweep(spec, out=tmp_path / f"r{workers}", progress=False)


def test_changed_spec_settings_are_not_silently_reused(swept: dict[str, Path], tmp_path: Path) -> None:
    spec = tmp_path / "changed.toml"
    spec.write_text(swept["spec"].read_text().replace("epochs = 1", "epochs = 2"))
    with pytest.raises(PctpError, match=r"5 of 5 cells failed .*made with other settings \(config changed"):
        from pctp_sumo.sweep import run_sweep

        run_sweep(spec, out=tmp_path / "r", progress=False)


def test_dataset_of_other_sizes_is_refused(swept: dict[str, Path], tmp_path: Path) -> None:
    """The data folder holds the recipe's 24 scenes; a spec asking for 12 of it does not use them."""
    spec = tmp_path / "other.toml"
    spec.write_text(swept["spec"].read_text().replace("[data]\n", "[data]\nscenarios = 12\n"))
    with pytest.raises(
        PctpError, match=r"holds 16/4/4 train/val/test scenes of recipe 'tiny' .* not the spec's"
    ):
        from pctp_sumo.sweep import run_sweep

        run_sweep(spec, out=tmp_path / "r", progress=False)
    assert not (tmp_path / "r").exists()


def test_dry_run_lists_cells_with_measured_costs(
    swept: dict[str, Path], capsys: pytest.CaptureFixture
) -> None:
    cells_before = sorted(p.name for p in swept["cells"].iterdir())
    assert main(["sweep", str(swept["spec"]), "--dry-run", "--set", "seeds=[0, 1]"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "10 cells: 5 done, 5 to run"
    # the seed-1 cells take their per-step cost from the finished seed-0 cells of the same method
    line = next(s for s in out.splitlines() if "h060-pctp-s1_2_6-seed1" in s)
    assert re.search(r"to run +4 steps × [\d.]+ s/step = \d+ s \(finished cells\)", line), line
    assert "h060-cv-seed1" in out and "no weights: evaluated only" in out
    assert re.search(r"^estimate: .* of training for 5 of the 5 cells to run", out, re.MULTILINE)
    assert sorted(p.name for p in swept["cells"].iterdir()) == cells_before  # nothing written


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="the optional ray extra is not installed")
def test_cells_run_as_ray_tasks_with_the_local_numbers(swept: dict[str, Path], tmp_path: Path) -> None:
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        runs = tmp_path / "ray_cells"
        argv = ["sweep", str(swept["spec"]), "--backend", "ray", "--quiet", "--out", str(tmp_path / "r")]
        argv += ["--set", f'runs="{runs}"', "--set", "horizons_s=[6]", "--set", "schedules=[]"]
        assert main(argv) == 0
    finally:
        ray.shutdown()
    assert sorted(p.name for p in runs.iterdir() if p.is_dir()) == ["h060-cv-seed0", "h060-pctp-s1_2_6-seed0"]
    for key in ("h060-cv-seed0", "h060-pctp-s1_2_6-seed0"):
        on_ray = json.loads((runs / key / "metrics.json").read_text())["by_horizon_s"]
        local = json.loads((swept["cells"] / key / "metrics.json").read_text())["by_horizon_s"]
        assert on_ray.keys() == local.keys(), key
        for h in local:
            assert on_ray[h] == pytest.approx(local[h], rel=1e-6), (key, h)
    assert (tmp_path / "r" / "report.md").is_file()
