"""The typed records between stages round-trip: a metrics.json's scores (written by ``eval`` and by
every sweep cell), a sweep cell's result, and the run's config.json."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from pctp_sumo.errors import PctpError
from pctp_sumo.metrics import score_predictions
from pctp_sumo.metrics.record import MetricsRecord, seconds_key
from pctp_sumo.sweep.result import CellResult, read_cell_result, write_cell_result


def _predictions(rows: int = 5, steps: int = 20, seed: int = 0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    target = np.cumsum(rng.normal(1.0, 0.3, (rows, steps, 2)), axis=1)
    loc = target[:, None] + rng.normal(0.0, 1.0, (rows, 6, steps, 2))
    prob = rng.dirichlet(np.ones(6), rows)
    return SimpleNamespace(
        scenario_ids=[f"s{i}" for i in range(rows)],
        track_ids=[str(i) for i in range(rows)],
        object_types=["vehicle"] * (rows - 1) + ["pedestrian"],
        loc=loc,
        prob=prob,
        target=target,
        target_valid=np.ones((rows, steps), bool),
        origin=np.zeros((rows, 2)),
        theta=np.zeros(rows),
    )


def _record() -> MetricsRecord:
    preds = _predictions()
    table = score_predictions(preds, ["straight", "left_turn", "straight", "straight", "stop"])
    return MetricsRecord.from_table(table, rows=len(preds.prob))


def test_metrics_are_keyed_in_seconds_and_round_trip_through_json() -> None:
    rec = _record()
    assert rec.horizon_steps == 20 and rec.rows == 5
    assert list(rec.by_horizon_s) == ["1", "2"]
    assert rec.metrics == rec.at_seconds(2.0) == rec.by_cut_steps()[20]
    assert set(rec.by_behaviour) == {"straight", "left_turn", "stop"}
    assert set(rec.by_object_type) == {"vehicle", "pedestrian"}
    back = MetricsRecord.from_json(json.loads(json.dumps(rec.to_json())), "x.json")
    assert back == rec


def test_a_cell_written_with_steps_reads_as_seconds() -> None:
    rec = _record()
    old = {"rows": 5, "by_cut": {str(k): v for k, v in rec.by_cut_steps().items()}}
    back = MetricsRecord.from_json(old, "old.json")
    assert back.by_horizon_s == rec.by_horizon_s and back.horizon_steps == 20
    assert seconds_key(5) == "0.5" and seconds_key(120) == "12"


def test_a_cell_result_round_trips_and_a_damaged_one_names_its_file(tmp_path: Path) -> None:
    result = CellResult(
        key="h020-pctp-s1_2-seed0",
        cell={"horizon": 20, "method": "pctp", "seed": 0},
        metrics=_record(),
        scored_rows=9,
        train_seconds=12.5,
        eval_seconds=1.5,
        steps=40,
        val_curve=({"step": 20.0, "val_brier_minFDE_6": 3.0}, {"step": 40.0, "val_brier_minFDE_6": 2.5}),
    )
    path = tmp_path / "metrics.json"
    write_cell_result(path, result)
    assert read_cell_result(path) == result
    path.write_text('{"key": "k", "by_horizon_s": {"1": [1, 2]}}')
    with pytest.raises(PctpError, match="metrics.json: not a metrics.json.*delete it to redo"):
        read_cell_result(path)


def test_a_runs_config_json_is_written_and_read_through_one_type(tmp_path: Path) -> None:
    from pctp_sumo.training.config import resolve_config
    from pctp_sumo.training.runinfo import RunRecord, read_run_info, write_run_info

    run = resolve_config("tiny", horizon=30, seed=3)
    record = RunRecord(
        horizon=30,
        num_history=50,
        seed=3,
        data=str(tmp_path / "data"),
        data_caches={"train": "a", "val": "b"},
        precision_used="fp32",
        num_parameters=7,
        versions={"torch": "x"},
        command="pctp-sumo train",
    )
    written = write_run_info(tmp_path, run, record)
    back = read_run_info(tmp_path)
    assert back == written and back.run.train.horizon == back.horizon == 30
    assert back.data == tmp_path / "data" and back.method == run.model.method
    raw = json.loads((tmp_path / "config.json").read_text())
    assert raw["train"]["horizon"] == raw["horizon"] == 30 and raw["precision_used"] == "fp32"
