"""Sweep specs, the grid plan, and the report built from finished cells (no training here; the end-to-end
run is in test_eval_sweep_e2e.py)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pctp_sumo.errors import PctpError
from pctp_sumo.sweep.report import write_report
from pctp_sumo.sweep.result import CellResult
from pctp_sumo.sweep.run import cell_config
from pctp_sumo.sweep.spec import Cell, load_spec, plan

SPEC = """
title = "test sweep"
preset = "tiny"
horizons_s = [3, 6]
methods = ["pctp", "qcnet", "cv"]
schedule = [1, 2, 6]
schedules = [[1], [1, 2, 6], [1, 3, 6]]
schedule_scaling = "interval"
seeds = [0, 1]
ablation_horizons_s = [6]

[data]
path = "DATA"

[[ablations]]
name = "no_msp"
use_msp = false

[train]
epochs = 1
"""


def _spec(tmp_path: Path, text: str = SPEC) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def test_plan_covers_the_grid_and_shares_equal_cells(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path))
    items = plan(spec)
    fams = pd.Series([it.family for it in items]).value_counts().to_dict()
    assert fams == {"methods": 2 * 3 * 2, "schedules": 2 * 3 * 2, "ablations": 1 * 2 * 2}
    keys = {it.cell.key for it in items}
    # shared with the methods' pctp cell: the [1,2,6] schedule cells, the 'full' ablation cells, and
    # [1,3,6] at 3 s, which scales to the same [1,3] as the default schedule
    assert len(keys) == len(items) - 2 * 2 - 1 * 2 - 1 * 2
    at30 = {it.label: it.cell.schedule for it in items if it.family == "schedules" and it.cell.horizon == 30}
    assert at30 == {
        "[1]": (1,),
        "[1, 2, 6]": (1, 3),
        "[1, 3, 6]": (1, 3),
    }  # intervals kept, snapped to divisors of 30
    assert Cell(60, "pctp", (1, 2, 6), True, False, True, 1).key == "h060-pctp-s1_2_6-nomsp-seed1"
    cfg = cell_config(spec, Cell(60, "pctp", (1, 2, 6), True, False, True, 1))
    assert cfg == {
        "preset": "tiny",
        "model": {
            "method": "pctp",
            "pivot_schedule": [1, 2, 6],
            "use_pp": True,
            "use_msp": False,
            "use_ptp": True,
        },
        "train": {"epochs": 1},
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('methods = ["pctp", "qcnet", "cv"]', 'methods = ["pctp", "lstm"]'), "is not one of"),
        (("schedules = [[1], [1, 2, 6], [1, 3, 6]]", "schedules = [[1, 7]]"), "do not divide"),
        (("horizons_s = [3, 6]", "horizons_s = [3, 6.05]"), "0.1 s steps"),
        (("ablation_horizons_s = [6]", "ablation_horizons_s = [9]"), "not one of horizons_s"),
        (("epochs = 1", "epochs = 1\nhorizon = 30"), "set by the grid"),
        (('title = "test sweep"', 'titel = "x"'), "unknown key 'titel'"),
    ],
)
def test_bad_specs_are_clear_errors(tmp_path: Path, change: tuple[str, str], message: str) -> None:
    path = _spec(tmp_path, SPEC.replace(*change))
    with pytest.raises(PctpError, match=message) as e:
        load_spec(path)
    assert str(path) in str(e.value)


def _fake_result(cell: Cell) -> CellResult:
    """Metrics that grow with the horizon; PCTP 10 % better than qcnet, cv twice as bad."""
    factor = {"pctp": 0.9, "qcnet": 1.0, "cv": 2.0}[cell.method] * (1 + 0.01 * cell.seed)
    by_cut = {}
    for cut in range(10, cell.horizon + 1, 10):
        base = cut / 10
        m = {}
        for k in (6, 1):
            m.update(
                {
                    f"minADE_{k}": 0.5 * base * factor,
                    f"minFDE_{k}": base * factor,
                    f"brier_minFDE_{k}": base * factor + 0.5,
                    f"MR_{k}": min(1.0, 0.1 * base * factor),
                    f"minADE_any_{k}": 0.4 * base * factor,
                }
            )
        by_cut[str(cut)] = m
    full = by_cut[str(cell.horizon)]
    by_behaviour = {"straight": {**full, "count": 30}, "left_turn": {**full, "minFDE_6": None, "count": 10}}
    record = {
        "by_cut": by_cut,
        "rows": 40,
        "train_seconds": 12.0,
        "key": cell.key,
        "by_behaviour": by_behaviour,
    }
    return CellResult.from_json(record, "fake")  # the layout of cells written before by_horizon_s


def test_report_from_finished_cells(tmp_path: Path) -> None:
    spec_path = _spec(tmp_path)
    spec = load_spec(spec_path)
    items = plan(spec)
    results = {it.cell.key: _fake_result(it.cell) for it in items}
    out = tmp_path / "report"
    md = write_report(spec, spec_path, items, results, out).read_text()
    for f in (
        "results.csv",
        "summary.csv",
        "gains.csv",
        "metric_vs_horizon.png",
        "gain_vs_horizon.png",
        "schedules.png",
        "ablations.png",
        "metric_vs_cut.png",
        "first_second.csv",
    ):
        assert (out / f).stat().st_size > 0, f
    gains = pd.read_csv(out / "gains.csv")
    q = gains[(gains["baseline"] == "qcnet") & (gains["horizon_s"] == 6)].iloc[0]
    assert q["minFDE_6_mean"] == pytest.approx(10.0)  # paired by seed: 10 % at every seed
    assert q["seeds"] == 2
    assert "lowest final-step error" in md and "pctp-sumo sweep" in md and "± " in md
    assert "PCTP vs qcnet: lower brier_minFDE_6 at 2 of 2 horizons; the relative gain is +8.6% at 3 s" in md
    assert "| cv | 12 | 12 |" in md  # training seconds per method
    assert "## By focal behaviour at 6 s" in md
    assert "| left_turn | 10 | – | – | – |" in md and "| straight | 30 | 5.427 ± 0.038 |" in md
    assert "`[1, 2, 6]` | `[1, 3]`" in md  # the schedule actually trained at 3 s is shown
    # the first second: 1 s error (pctp 0.9, qcnet 1.0, cv 2.0 × 1.005 over seeds 0-1) and PCTP's ratio
    assert (
        "## The first second" in md and "| qcnet | 0.90× | 0.90× |" in md and "| cv | 0.45× | 0.45× |" in md
    )
    first = pd.read_csv(out / "first_second.csv").set_index(["label", "horizon_s"])
    assert first.loc[("pctp", 6.0), "minFDE_6_mean"] == pytest.approx(0.9 * 1.005)
    assert first.loc[("qcnet", 3.0), "pctp_over_this"] == pytest.approx(0.9)
    summary = pd.read_csv(out / "summary.csv")
    row = summary[(summary["family"] == "methods") & (summary["label"] == "cv") & (summary["horizon_s"] == 3)]
    assert row["minFDE_6_mean"].iloc[0] == pytest.approx(3 * 2.0 * 1.005)


def test_report_only_needs_finished_cells(tmp_path: Path) -> None:
    from pctp_sumo.sweep.run import run_sweep

    with pytest.raises(PctpError, match="no finished cells"):
        text = SPEC.replace('title = "test sweep"', f'title = "test sweep"\nruns = "{tmp_path}/cells"')
        run_sweep(_spec(tmp_path, text), out=tmp_path / "r", only_report=True, progress=False)


def test_family_seeds_override_the_default(tmp_path: Path) -> None:
    text = SPEC.replace("seeds = [0, 1]", "seeds = [0, 1]\nschedule_seeds = [3]\nablation_seeds = [0]")
    items = plan(load_spec(_spec(tmp_path, text)))
    seeds = {
        f: sorted({it.cell.seed for it in items if it.family == f})
        for f in ("methods", "schedules", "ablations")
    }
    assert seeds == {"methods": [0, 1], "schedules": [3], "ablations": [0]}


def test_a_failing_cell_is_reported_and_the_rest_still_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pctp_sumo.sweep import run as sweep

    text = SPEC.replace('title = "test sweep"', f'title = "test sweep"\nruns = "{tmp_path}/cells"')
    spec_path = _spec(tmp_path, text)
    bad = "h060-qcnet-seed1"

    def fake_cell(spec, cell, cell_dir, data, progress):
        if cell.key == bad:
            raise PctpError("train: loss became NaN at step 3")
        return _fake_result(cell)

    monkeypatch.setattr(sweep, "ensure_data", lambda spec, path, progress: tmp_path)
    monkeypatch.setattr(sweep, "run_cell", fake_cell)
    with pytest.raises(PctpError, match=f"1 of 20 cells failed \\(first: {bad}: train: loss became NaN"):
        sweep.run_sweep(spec_path, out=tmp_path / "r", progress=False)
    md = (tmp_path / "r" / "report.md").read_text()
    assert f"- `{bad}`: train: loss became NaN at step 3" in md and "19 of 20 cells finished" in md


def test_report_without_pctp_says_what_could_not_be_computed(tmp_path: Path) -> None:
    text = SPEC.replace('methods = ["pctp", "qcnet", "cv"]', 'methods = ["qcnet", "cv"]')
    text = text.replace("schedules = [[1], [1, 2, 6], [1, 3, 6]]\n", "").split("[[ablations]]")[0]
    spec_path = _spec(tmp_path, text + "[train]\nepochs = 1\n")
    spec = load_spec(spec_path)
    items = plan(spec)
    results = {it.cell.key: _fake_result(it.cell) for it in items}
    md = write_report(spec, spec_path, items, results, tmp_path / "r").read_text()
    assert "PCTP is not among the spec's methods: its gain over the baselines was not computed." in md
    assert "At 6 s the lowest brier_minFDE_6 is qcnet" in md
    assert not (tmp_path / "r" / "gain_vs_horizon.png").exists()
    assert pd.read_csv(tmp_path / "r" / "gains.csv").empty


def test_sweep_where_no_pctp_cell_finishes_still_writes_the_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from pctp_sumo.cli import main
    from pctp_sumo.sweep import run as sweep

    text = SPEC.replace('title = "test sweep"', f'title = "test sweep"\nruns = "{tmp_path}/cells"')
    spec_path = _spec(tmp_path, text)

    def fake_cell(spec, cell, cell_dir, data, progress):
        if cell.method == "pctp":
            raise PctpError(f"{cell_dir}: loss is not finite at epoch 1, step 1")
        return _fake_result(cell)

    monkeypatch.setattr(sweep, "ensure_data", lambda spec, path, progress: tmp_path)
    monkeypatch.setattr(sweep, "run_cell", fake_cell)
    assert main(["sweep", str(spec_path), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "12 of 20 cells failed" in err and "rerun the same command" in err
    md = (tmp_path / "r" / "report.md").read_text()
    assert (
        "No PCTP cell of the methods family finished: its gain over the baselines could not be computed."
        in md
    )
    assert "At 3 s no finished cell for pctp" in md and "8 of 20 cells finished" in md


def test_sweep_where_no_cell_finishes_writes_a_report_of_the_failures(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pctp_sumo.sweep import run as sweep

    text = SPEC.replace('title = "test sweep"', f'title = "test sweep"\nruns = "{tmp_path}/cells"')

    def fake_cell(spec, cell, cell_dir, data, progress):
        raise PctpError("loss is not finite")

    monkeypatch.setattr(sweep, "ensure_data", lambda spec, path, progress: tmp_path)
    monkeypatch.setattr(sweep, "run_cell", fake_cell)
    with pytest.raises(PctpError, match="20 of 20 cells failed"):
        sweep.run_sweep(_spec(tmp_path, text), out=tmp_path / "r", progress=False)
    md = (tmp_path / "r" / "report.md").read_text()
    assert "0 of 20 cells finished" in md and "No cell finished: no metric" in md
    assert not (tmp_path / "r" / "results.csv").exists()
