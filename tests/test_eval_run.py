"""Breakdown tables and the eval outputs (table, JSON, submission) on hand-made predictions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

from pctp_sumo.cli import main
from pctp_sumo.data.features import to_agent_frame
from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.run_eval import evaluate_predictions, focal_behaviours, format_step_diagnostics
from pctp_sumo.evaluation.submission import read_submission
from pctp_sumo.metrics import breakdown_table, compute_metrics, terminal_summary
from pctp_sumo.training.predict import Predictions
from pctp_sumo.training.runinfo import checkpoint_path


def _preds(s: int = 12, f: int = 60, seed: int = 0) -> Predictions:
    rng = np.random.default_rng(seed)
    target = np.cumsum(rng.normal(size=(s, f, 2)), axis=1)
    loc = target[:, None] + np.cumsum(rng.normal(scale=0.5, size=(s, 6, f, 2)), axis=2)
    logits = rng.normal(size=(s, 6))
    return Predictions(
        scenario_ids=[f"id{i:02d}" for i in range(s)],
        track_ids=[str(i + 10) for i in range(s)],
        object_types=["vehicle" if i % 3 else "pedestrian" for i in range(s)],
        loc=loc,
        prob=np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True),
        target=target,
        target_valid=np.ones((s, f), dtype=bool),
        origin=rng.uniform(-300, 300, size=(s, 2)),
        theta=rng.uniform(-np.pi, np.pi, size=s),
    )


def test_breakdown_groups_equal_metrics_on_subsets() -> None:
    p = _preds()
    labels = ["a" if i < 5 else "b" for i in range(12)]
    df = breakdown_table(p.loc, p.prob, p.target, None, {"behaviour": labels})
    assert sorted(set(df["horizon_s"])) == [1, 2, 3, 4, 5, 6]
    row = df[(df["breakdown"] == "behaviour") & (df["group"] == "b") & (df["horizon_steps"] == 30)].iloc[0]
    ref = compute_metrics(p.loc[5:, :, :30], p.prob[5:], p.target[5:, :30])
    assert row["count"] == 7
    for key, value in ref.items():
        assert row[key] == pytest.approx(value, abs=1e-12)
    text = terminal_summary(df)
    assert "by behaviour at 6 s" in text and "minFDE_6" in text


@pytest.mark.filterwarnings("ignore:The inplace keyword")  # av2 0.3.6's own pandas call
def test_evaluate_predictions_writes_table_json_and_submission(tmp_path: Path) -> None:
    p = _preds()
    res = evaluate_predictions(
        p, tmp_path / "m.csv", tmp_path / "sub.parquet", behaviours=["straight"] * 12, meta={"split": "val"}
    )
    table = pd.read_csv(res.metrics_path)
    assert set(table["breakdown"]) == {"all", "behaviour", "object_type"}
    assert set(table[table["breakdown"] == "object_type"]["group"]) == {"vehicle", "pedestrian"}
    payload = json.loads(res.json_path.read_text())
    full = compute_metrics(p.loc, p.prob, p.target)
    assert payload["metrics"]["minFDE_6"] == pytest.approx(full["minFDE_6"], abs=1e-12)
    assert set(payload["by_horizon_s"]) == {"1", "2", "3", "4", "5", "6"}
    assert "lowest final-step error" in payload["conventions"]
    # the submission is in the map frame: back in each agent's frame it is the prediction again
    sub = read_submission(res.submission_path)
    assert sub.scenario_ids == p.scenario_ids
    back = to_agent_frame(sub.loc, p.origin[:, None], p.theta[:, None])
    order = np.argsort(-p.prob, axis=1, kind="stable")
    np.testing.assert_allclose(back, np.take_along_axis(p.loc, order[:, :, None, None], axis=1), atol=1e-9)
    assert len(ChallengeSubmission.from_parquet(res.submission_path).predictions) == 12


def test_split_without_ground_truth_writes_submission_only(tmp_path: Path) -> None:
    p = _preds(s=4)
    p.target_valid[:] = False
    res = evaluate_predictions(p, tmp_path / "m.parquet", tmp_path / "s.parquet")
    assert res.metrics_path is None and res.submission_path.is_file()
    assert json.loads(res.json_path.read_text())["ground_truth"] is False


def test_nan_predictions_are_refused(tmp_path: Path) -> None:
    p = _preds(s=4)
    p.loc[2, 1, 7] = np.nan
    with pytest.raises(PctpError, match="NaN"):
        evaluate_predictions(p, tmp_path / "m.csv", tmp_path / "s.parquet")


def test_behaviours_from_manifest(tmp_path: Path) -> None:
    pd.DataFrame({"scenario_id": ["x", "y"], "focal_behaviour": ["left_turn", "straight"]}).to_parquet(
        tmp_path / "manifest.parquet"
    )
    assert focal_behaviours(tmp_path, ["y", "x", "z"]) == ["straight", "left_turn", "unknown"]
    assert focal_behaviours(tmp_path / "nowhere", ["x"]) is None


def test_run_without_checkpoint_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text("{}")
    with pytest.raises(PctpError, match="no checkpoint"):
        checkpoint_path(tmp_path / "run")
    assert main(["eval", "--run", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "no checkpoint" in err and len(err.strip().splitlines()) == 1


def test_step_diagnostics_in_json_and_by_hand(tmp_path: Path) -> None:
    p = _preds(s=5, f=20)
    p.target_valid[3, 15:] = False  # a row that ends early: its best mode is chosen at step 15
    p.target_valid[:, 7] = False  # a step nobody is valid at: NaN in the table, null in the JSON
    res = evaluate_predictions(p, tmp_path / "m.csv", None)
    diag = json.loads(res.json_path.read_text())["step_diagnostics"]
    dist = np.linalg.norm(p.loc - p.target[:, None], axis=-1)
    assert diag["t_s"][:3] == [0.1, 0.2, 0.3] and len(diag["t_s"]) == 20
    ok = p.target_valid[:, 4]
    assert diag["min_over_modes_m"][4] == pytest.approx(dist[ok, :, 4].min(1).mean())
    last = np.array([19, 19, 19, 14, 19])
    best = dist[np.arange(5), :, last].argmin(1)
    assert diag["best_mode_m"][16] == pytest.approx(dist[[0, 1, 2, 4], best[[0, 1, 2, 4]], 16].mean())
    assert diag["min_over_modes_m"][7] is None and diag["rows"][7] == 0
    centre = p.loc[:, :, 9].mean(1, keepdims=True)
    spread = np.linalg.norm(p.loc[:, :, 9] - centre, axis=-1).mean()
    assert set(diag["mode_spread_m"]) == {"1", "2"}
    assert diag["mode_spread_m"]["1"] == pytest.approx(spread)
    # step lengths of the best mode, from the origin on; a jump of the best mode shows at its step
    path = np.concatenate([np.zeros((5, 1, 2)), p.loc[np.arange(5), best]], 1)
    steps = np.linalg.norm(np.diff(path, axis=1), axis=-1)
    assert diag["best_mode_step_m"][0] == pytest.approx(steps[:, 0].mean())
    assert diag["best_mode_step_m"][12] == pytest.approx(steps[:, 12].mean())
    assert diag["best_mode_step_m"][16] == pytest.approx(steps[[0, 1, 2, 4], 16].mean())  # row 3 ended
    assert diag["best_mode_step_m"][8] is None  # its previous step (7) is valid for nobody
    true = np.linalg.norm(np.diff(np.concatenate([np.zeros((5, 1, 2)), p.target], 1), axis=1), axis=-1)
    assert diag["true_step_m"][4] == pytest.approx(true[:, 4].mean())
    p.loc[:, :, 10:] += 50.0  # every mode jumps 50 m sideways at step 10 (1.1 s)
    diag = json.loads(evaluate_predictions(p, tmp_path / "j.csv", None).json_path.read_text())[
        "step_diagnostics"
    ]
    assert diag["best_mode_step_m"][10] > 40 and max(diag["best_mode_step_m"][11:15]) < 40
    assert "largest best-mode step beyond the truth" in format_step_diagnostics(diag)
    assert "at 1.1 s" in format_step_diagnostics(diag)
    # identical modes have no spread
    p.loc[:] = p.loc[:, :1]
    res = evaluate_predictions(p, tmp_path / "m2.csv", None)
    assert json.loads(res.json_path.read_text())["step_diagnostics"]["mode_spread_m"]["2"] < 1e-9
