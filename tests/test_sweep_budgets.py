"""The budget axis end to end on a real (tiny) SUMO dataset: eval/budget_smoke.toml trains one WSD
run per method and seed on two processes, scores each cool-down branch as a cell, and writes the
budget sections; a rerun skips the finished cells; ``eval`` scores a branch as the sweep did."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest
import torch

from pctp_sumo.cli import main
from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.budget_report import equal_compute_budget
from pctp_sumo.sweep.estimate import budget_cell_steps
from pctp_sumo.sweep.result import read_cell_result
from pctp_sumo.sweep.run import run_order, run_sweep
from pctp_sumo.sweep.spec import load_spec, plan

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "eval" / "budget_smoke.toml"


def _spec_text(root: Path) -> str:
    text = SMOKE.read_text()
    text = text.replace('path = "data/tiny"', f'path = "{root / "data"}"')
    text = text.replace('recipe = "datasets/tiny.toml"', f'recipe = "{REPO / "datasets" / "tiny.toml"}"')
    return text.replace("budgets = [4, 8]", f'budgets = [4, 8]\nruns = "{root / "cells"}"')


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("budgets")
    spec = root / "budget_smoke.toml"
    spec.write_text(_spec_text(root))
    assert main(["sweep", str(spec), "--out", str(root / "report"), "--quiet"]) == 0
    return {"root": root, "spec": spec, "report": root / "report", "cells": root / "cells"}


def test_plan_has_a_cell_per_budget_and_runs_budgets_in_order(tmp_path: Path) -> None:
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(_spec_text(tmp_path))
    items = plan(load_spec(spec_path))
    keys = [it.cell.key for it in items]
    assert "h060-pctp-s1_2_6-seed0-b000004" in keys and "h060-cv-seed1" in keys
    assert len(keys) == 2 * 2 * 2 + 2  # pctp, qcnet x 2 seeds x 2 budgets; cv once per seed
    order = run_order({it.cell.key: it.cell for it in items})
    assert [c.budget for c in order] == [0, 0] + [4] * 4 + [8] * 4


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("budgets = [4, 8]", "budgets = [8, 4]", "budgets must be positive and strictly increasing"),
        ("budgets = [4, 8]", "budgets = [0, 8]", "budgets must be positive and strictly increasing"),
        ("[train]\n", '[train]\nschedule = "cosine"\n', "train.schedule is set by the grid"),
        ("[train]\n", "[train]\ncooldowns = [2]\n", "train.cooldowns is set by the grid"),
    ],
)
def test_bad_budgets_are_refused(tmp_path: Path, old: str, new: str, message: str) -> None:
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(_spec_text(tmp_path).replace(old, new))
    with pytest.raises(PctpError, match=message):
        load_spec(spec_path)


def test_wsd_settings_are_checked_before_anything_runs(tmp_path: Path) -> None:
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(_spec_text(tmp_path).replace("steps_per_epoch = 2", "steps_per_epoch = 3"))
    with pytest.raises(
        PctpError, match=f"{spec_path}: cell h060-pctp-s1_2_6-seed0-b000004: train.cooldowns: 4 and its"
    ):
        run_sweep(spec_path, out=tmp_path / "r", progress=False)
    assert not (tmp_path / "data").exists() and not (tmp_path / "cells").exists()


def test_budget_cells_and_report(swept: dict[str, Path]) -> None:
    cells = sorted(p.name for p in swept["cells"].iterdir() if p.is_dir())
    assert "h060-pctp-s1_2_6-seed0" in cells  # the run: trunk and branches
    assert {"h060-pctp-s1_2_6-seed0-b000004", "h060-qcnet-seed1-b000008", "h060-cv-seed0"} <= set(cells)
    trunk = swept["cells"] / "h060-pctp-s1_2_6-seed0" / "run"
    assert sorted(p.name for p in trunk.glob("cooldown-*")) == ["cooldown-000004", "cooldown-000008"]
    res = json.loads((swept["cells"] / "h060-pctp-s1_2_6-seed0-b000008" / "metrics.json").read_text())
    assert (
        res["steps"] == 12 and res["cell"]["budget"] == 8 and res["cooldown_seconds"] < res["train_seconds"]
    )
    md = (swept["report"] / "report.md").read_text()
    assert "10 of 10 cells finished" in md  # every budget; the other sections read the largest (and cv)
    for heading in (
        "## Reading over the training budget",
        "## PCTP's gap against the training budget",
        "## Equal compute",
        "## Convergence over the budget",
        "## Measured cost of the budget runs",
    ):
        assert heading in md
    gaps = pd.read_csv(swept["report"] / "budget_gaps.csv")
    assert set(gaps["reading"]) == {"equal steps", "equal compute"} and set(gaps["budget"]) == {4, 8}
    assert (gaps["seeds"] == 2).all()
    for png in ("budget_gain.png", "budget_curves.png"):
        assert (swept["report"] / png).read_bytes()[:4] == b"\x89PNG"


def test_rerun_skips_and_eval_scores_a_branch(
    swept: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    assert main(["sweep", str(swept["spec"]), "--out", str(swept["report"])]) == 0
    assert "10 of 10 cells done; 0 to run" in capsys.readouterr().out
    branch = swept["cells"] / "h060-qcnet-seed0" / "run" / "cooldown-000004"
    out = tmp_path / "m.csv"
    assert main(["eval", "--run", str(branch), "--out", str(out)]) == 0
    payload = json.loads(out.with_suffix(".json").read_text())
    cell = read_cell_result(swept["cells"] / "h060-qcnet-seed0-b000004" / "metrics.json")
    assert payload["metrics"]["minFDE_6"] == pytest.approx(cell.metrics.metrics["minFDE_6"], abs=1e-9)


def test_dry_run_counts_each_budget_cell_as_what_it_adds_to_its_run(
    swept: dict[str, Path], capsys: pytest.CaptureFixture
) -> None:
    # a third budget on the finished smoke runs: their trunks exist, so its cells are partial, and
    # each costs the trunk from 8 to 16 steps plus its own cool-down of 16 x 0.5 = 8
    assert main(["sweep", str(swept["spec"]), "--dry-run", "--set", "budgets=[4, 8, 16]"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "14 cells: 10 done, 4 to run"
    b16 = [s for s in lines if s.strip().startswith("h060-") and "-b000016" in s]
    assert len(b16) == 4 and all("partial" in s and " 16 steps ×" in s for s in b16), b16
    assert budget_cell_steps((4, 8, 16), 0.5, 4) == 4 + 2
    assert budget_cell_steps((4, 8, 16), 0.5, 8) == 4 + 4
    # a run's cells together are the run: the trunk to 16 and the three cool-downs
    assert sum(budget_cell_steps((4, 8, 16), 0.5, b) for b in (4, 8, 16)) == 16 + 2 + 4 + 8


def test_a_part_run_study_names_every_cell_still_to_run(swept: dict[str, Path], tmp_path: Path) -> None:
    # a larger budget added to the finished smoke runs: the report reads budgets 4 and 8 and names
    # the four budget-16 cells as not run, though its other sections read only the headline budget
    out = tmp_path / "report"
    args = ["sweep", str(swept["spec"]), "--report-only", "--out", str(out), "--set", "budgets=[4, 8, 16]"]
    assert main(args) == 0
    md = (out / "report.md").read_text()
    assert "10 of 14 cells finished" in md
    line = next(s for s in md.splitlines() if s.startswith("**Not run yet**"))
    assert line.startswith("**Not run yet** (4 cells;") and line.count("-b000016`") == 4, line


def test_equal_compute_pairs_only_budgets_within_half_a_doubling() -> None:
    rival = {500: 300.0, 1000: 600.0}
    assert equal_compute_budget(820.0, rival) == 1000  # within a factor 1.41 of 600 s
    assert equal_compute_budget(620.0, rival) == 1000
    assert equal_compute_budget(400.0, rival) == 500  # nearer 300 than 600 on a log scale
    assert equal_compute_budget(900.0, rival) is None  # 1.5 x QCNet-style's largest
    assert equal_compute_budget(1200.0, rival) is None
    assert equal_compute_budget(100.0, rival) is None
    assert equal_compute_budget(0.0, rival) is None


def test_budget_sections_rebuild_from_the_reports_archive_without_the_cache(
    swept: dict[str, Path], tmp_path: Path, rebuild_report_without_cache: Callable[[Path, Path, Path], int]
) -> None:
    # a fresh clone has the committed report folder and no cells: the smaller budget's cells come
    # from the archive (focal rows only), and the rebuilt report is the same bytes
    report = swept["report"]
    rows = pd.read_parquet(report / "cell_rows.parquet")
    small = rows[rows["cell"].str.endswith("-b000004")]
    assert small["cell"].nunique() == 4 and small["is_focal"].all()
    assert not rows[rows["cell"].str.endswith("-b000008")]["is_focal"].all()  # the headline: every agent
    clone = tmp_path / "report"
    shutil.copytree(report, clone)
    for name in ("report.md", "budget_gaps.csv", "budget_errors.csv"):
        (clone / name).unlink()
    assert rebuild_report_without_cache(swept["spec"], swept["cells"], clone) == 0
    for name in ("report.md", "budget_gaps.csv", "budget_errors.csv", "cell_rows.parquet", "cells.json"):
        assert (clone / name).read_bytes() == (report / name).read_bytes(), name
    assert "10 of 10 cells finished" in (clone / "report.md").read_text()
