"""Our submission Parquet files read back with av2's own ChallengeSubmission."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from av2.datasets.motion_forecasting.eval.submission import ChallengeSubmission

from pctp_sumo.errors import PctpError
from pctp_sumo.evaluation.submission import read_submission, untie_probabilities, write_submission
from pctp_sumo.metrics import compute_metrics


def _random(s: int, k: int = 6, f: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    loc = rng.normal(size=(s, k, f, 2)).cumsum(axis=2) + rng.uniform(-500, 500, size=(s, 1, 1, 2))
    logits = rng.normal(size=(s, k)).astype(np.float32)
    prob = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)  # float32, like a model's softmax
    return loc, prob


@pytest.mark.filterwarnings("ignore:The inplace keyword")  # av2 0.3.6's own pandas call
def test_av2_reads_our_submission_back(tmp_path: Path) -> None:
    loc, prob = _random(7)
    prob[3] = 1 / 6  # all tied: av2's unstable sort must not reorder them
    prob[4, :2] = prob[4, 2]  # a partial tie
    prob[4] /= prob[4].sum()
    assert prob[4, 0] == prob[4, 1]
    ids = [f"scen{i}" for i in (5, 2, 6, 0, 1, 4, 3)]
    tracks = [str(100 + i) for i in range(7)]
    path = write_submission(tmp_path / "sub.parquet", ids, tracks, loc, prob)

    sub = ChallengeSubmission.from_parquet(path)
    assert sorted(sub.predictions) == sorted(ids)
    p_expected = untie_probabilities(prob)
    for i, sid in enumerate(ids):
        probs, trajs = sub.predictions[sid]
        assert list(trajs) == [tracks[i]]
        order = np.argsort(-p_expected[i], kind="stable")
        np.testing.assert_array_equal(trajs[tracks[i]], loc[i, order])
        np.testing.assert_array_equal(probs, p_expected[i, order])
        assert len(set(probs.tolist())) == len(probs)  # no exact ties
        assert probs.sum() == pytest.approx(1.0, abs=1e-12)


def test_round_trip_keeps_metrics(tmp_path: Path) -> None:
    loc, prob = _random(30, f=40, seed=1)
    prob[0] = 1 / 6
    gt = loc[:, 0] + 0.5
    ids = [f"s{i:03d}" for i in range(30)]
    sub = read_submission(write_submission(tmp_path / "a.parquet", ids, ["1"] * 30, loc, prob))
    assert sub.scenario_ids == ids and sub.loc.shape == (30, 6, 40, 2)
    before = compute_metrics(loc, prob, gt)
    after = compute_metrics(sub.loc, sub.prob, gt)
    for key in before:
        assert after[key] == pytest.approx(before[key], abs=1e-7), key


def test_untie_keeps_untied_rows_and_order() -> None:
    p = np.array([[0.5, 0.3, 0.2], [0.25, 0.25, 0.5]])
    q = untie_probabilities(p)
    np.testing.assert_allclose(q[0], p[0], rtol=0, atol=1e-15)
    assert q[1, 2] > q[1, 0] > q[1, 1]  # tie broken towards the lower mode index
    np.testing.assert_allclose(q.sum(axis=1), 1.0, atol=1e-15)


def test_bad_predictions_are_refused(tmp_path: Path) -> None:
    loc, prob = _random(3)
    bad = loc.copy()
    bad[1, 0, 5, 1] = np.nan
    with pytest.raises(PctpError, match="NaN"):
        write_submission(tmp_path / "x.parquet", ["a", "b", "c"], ["1"] * 3, bad, prob)
    with pytest.raises(PctpError, match="sum to 1"):
        write_submission(tmp_path / "x.parquet", ["a", "b", "c"], ["1"] * 3, loc, prob * 0.9)
    with pytest.raises(PctpError, match="twice"):
        write_submission(tmp_path / "x.parquet", ["a", "a", "c"], ["1"] * 3, loc, prob)
    assert not (tmp_path / "x.parquet").exists()
