"""AV2 metrics against the av2 package's own per-actor functions (to 1e-9) and hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest
from av2.datasets.motion_forecasting.eval import metrics as av2m

from pctp_sumo.errors import PctpError
from pctp_sumo.metrics.av2 import (
    compute_metrics,
    horizon_cuts,
    metrics_by_horizon,
    row_metrics,
)


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def _av2_reference(pred: np.ndarray, prob: np.ndarray, gt: np.ndarray, k: int) -> dict[str, float]:
    """The leaderboard aggregation written out per scenario on top of av2's functions."""
    acc: dict[str, list[float]] = {m: [] for m in ("minADE", "minFDE", "brier_minFDE", "MR", "minADE_any")}
    for s in range(len(pred)):
        top = np.argsort(-prob[s], kind="stable")[:k]
        f, p = pred[s, top], prob[s, top]
        ade = av2m.compute_ade(f, gt[s])
        fde = av2m.compute_fde(f, gt[s])
        missed = av2m.compute_is_missed_prediction(f, gt[s], 2.0)
        bfde = av2m.compute_brier_fde(f, gt[s], p / p.sum(), normalize=True)
        best = int(np.argmin(fde))
        acc["minADE"].append(ade[best])
        acc["minFDE"].append(fde[best])
        acc["brier_minFDE"].append(bfde[best])
        acc["MR"].append(float(missed[best]))
        acc["minADE_any"].append(ade.min())
    return {f"{m}_{k}": float(np.mean(v)) for m, v in acc.items()}


def test_av2_doc_deterministic_case() -> None:
    """Numbers from the av2 package's per-actor functions: modes A (+1 m), B (+3 m then exact at the
    end), C (+2.5 m); p = .6/.3/.1."""
    t = np.arange(60, dtype=np.float64)
    gt = np.stack([t + 1, np.zeros(60)], axis=1)
    a = gt + [0.0, 1.0]
    b = gt + [0.0, 3.0]
    b[-1] = gt[-1]
    c = gt + [0.0, 2.5]
    pred = np.stack([a, b, c])[None]
    prob = np.array([[0.6, 0.3, 0.1]])
    m = compute_metrics(pred, prob, gt[None], ks=(6, 1))
    assert m["minFDE_6"] == pytest.approx(0.0, abs=1e-12)
    assert m["minADE_6"] == pytest.approx(2.95, abs=1e-12)
    assert m["minADE_any_6"] == pytest.approx(1.0, abs=1e-12)
    assert m["brier_minFDE_6"] == pytest.approx(0.49, abs=1e-12)
    assert m["MR_6"] == 0.0
    # K = 1 keeps mode A only (p renormalised to 1, so no Brier penalty).
    assert m["minFDE_1"] == pytest.approx(1.0) and m["minADE_1"] == pytest.approx(1.0)
    assert m["brier_minFDE_1"] == pytest.approx(1.0) and m["MR_1"] == 0.0


def test_av2_doc_random_case() -> None:
    """av2's per-actor functions on this random case give k*=4, minFDE 1.073047, minADE 0.673353,
    b-minFDE 1.953654."""
    rng = np.random.default_rng(0)
    gt = np.cumsum(rng.normal(size=(60, 2)), axis=0)
    pred = gt + np.cumsum(rng.normal(scale=1.5, size=(6, 60, 2)), axis=1) * 0.2
    p = _softmax(rng.normal(size=6))
    rows = row_metrics(pred[None], p[None], gt[None], ks=(6, 1))
    assert rows[6].best_mode[0] == 4 and rows[1].best_mode[0] == 5
    assert rows[6].fde[0] == pytest.approx(1.073047, abs=1e-6)
    assert rows[6].ade[0] == pytest.approx(0.673353, abs=1e-6)
    assert rows[6].brier_fde[0] == pytest.approx(1.953654, abs=1e-6)
    assert rows[1].ade[0] == pytest.approx(1.270075, abs=1e-6)
    assert rows[1].fde[0] == pytest.approx(1.997367, abs=1e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("k", [1, 3, 6])
def test_agrees_with_av2_on_random_batches(seed: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    s, m, f = 200, 6, 60
    gt = np.cumsum(rng.normal(size=(s, f, 2)), axis=1)
    pred = gt[:, None] + np.cumsum(rng.normal(scale=0.8, size=(s, m, f, 2)), axis=2)
    prob = _softmax(rng.normal(size=(s, m)) * 2)
    ours = compute_metrics(pred, prob, gt, ks=(k,))
    ref = _av2_reference(pred, prob, gt, k)
    assert ours.keys() == ref.keys()
    for key in ref:
        assert abs(ours[key] - ref[key]) < 1e-9, key
    assert 0.0 < ours[f"MR_{k}"] < 1.0  # the case exercises both hits and misses


def test_minade_is_at_endpoint_best_mode_not_min_ade() -> None:
    gt = np.zeros((1, 10, 2))
    good_path_bad_end = np.zeros((10, 2))
    good_path_bad_end[-1] = [3.0, 0.0]
    bad_path_good_end = np.full((10, 2), 1.0)
    bad_path_good_end[-1] = [0.0, 0.0]
    pred = np.stack([good_path_bad_end, bad_path_good_end])[None]
    m = compute_metrics(pred, np.array([[0.5, 0.5]]), gt, ks=(6,))
    assert m["minFDE_6"] == 0.0
    assert m["minADE_6"] == pytest.approx(9 * np.sqrt(2) / 10)
    assert m["minADE_any_6"] == pytest.approx(0.3)
    assert m["MR_6"] == 0.0


def test_miss_threshold_is_strict() -> None:
    gt = np.zeros((2, 5, 2))
    pred = np.zeros((2, 1, 5, 2))
    pred[0, 0, -1] = [2.0, 0.0]  # exactly 2.0 m: not a miss
    pred[1, 0, -1] = [2.0 + 1e-9, 0.0]
    rows = row_metrics(pred, np.ones((2, 1)), gt, ks=(6,))[6]
    assert rows.miss.tolist() == [False, True]


def test_top_k_is_by_probability_and_renormalised() -> None:
    """The least probable mode is exact; K=2 must drop it and renormalise the other two."""
    gt = np.zeros((1, 4, 2))
    pred = np.stack([np.full((4, 2), 1.0), np.full((4, 2), 2.0), np.zeros((4, 2))])[None]
    prob = np.array([[0.5, 0.3, 0.2]])
    m = compute_metrics(pred, prob, gt, ks=(2, 3))
    assert m["minFDE_3"] == 0.0
    assert m["minFDE_2"] == pytest.approx(np.sqrt(2))
    assert m["brier_minFDE_2"] == pytest.approx(np.sqrt(2) + (1 - 0.5 / 0.8) ** 2)


def test_fewer_modes_than_k_scores_all_modes() -> None:
    gt = np.zeros((1, 4, 2))
    pred = np.ones((1, 1, 4, 2))
    m = compute_metrics(pred, np.ones((1, 1)), gt)
    assert m["minFDE_6"] == m["minFDE_1"] == pytest.approx(np.sqrt(2))


def test_torch_input_gives_same_numbers() -> None:
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    pred = rng.normal(size=(20, 6, 30, 2))
    gt = rng.normal(size=(20, 30, 2))
    prob = _softmax(rng.normal(size=(20, 6)))
    a = compute_metrics(pred, prob, gt)
    b = compute_metrics(torch.from_numpy(pred), torch.from_numpy(prob), torch.from_numpy(gt))
    assert a == b


def test_valid_mask_uses_last_valid_step_and_drops_empty_rows() -> None:
    gt = np.zeros((3, 5, 2))
    pred = np.zeros((3, 1, 5, 2))
    pred[:, 0, :, 0] = np.arange(5)  # error at step t is t metres
    valid = np.ones((3, 5), dtype=bool)
    valid[1, 3:] = False  # last valid step is 2
    valid[2] = False  # no ground truth at all: not scored
    rows = row_metrics(pred, np.ones((3, 1)), gt, valid, ks=(6,))[6]
    assert rows.scored.tolist() == [True, True, False]
    assert rows.fde[:2].tolist() == [4.0, 2.0]
    assert rows.ade[:2].tolist() == [2.0, 1.0]
    m = rows.mean()
    assert m["minFDE_6"] == 3.0 and m["MR_6"] == 0.5


def test_horizon_cuts_reselect_best_mode() -> None:
    """Mode 0 is right for the first second then drifts; mode 1 is the reverse."""
    f = 20
    gt = np.zeros((1, f, 2))
    pred = np.zeros((1, 2, f, 2))
    pred[0, 0, 10:, 1] = 5.0
    pred[0, 1, :10, 1] = 5.0
    by_cut = metrics_by_horizon(pred, np.array([[0.5, 0.5]]), gt, ks=(6,))
    assert list(by_cut) == [10, 20]
    assert by_cut[10]["minFDE_6"] == 0.0 and by_cut[10]["minADE_6"] == 0.0
    assert by_cut[20]["minFDE_6"] == 0.0 and by_cut[20]["minADE_6"] == 2.5
    # The full-length cut is the plain metric.
    assert by_cut[20] == compute_metrics(pred, np.array([[0.5, 0.5]]), gt, ks=(6,))


def test_horizon_cuts_list() -> None:
    assert horizon_cuts(60) == [10, 20, 30, 40, 50, 60]
    assert horizon_cuts(25) == [10, 20, 25]
    assert horizon_cuts(5) == [5]


def test_bad_predictions_raise_clear_errors() -> None:
    gt = np.zeros((2, 5, 2))
    pred = np.zeros((2, 3, 5, 2))
    prob = np.full((2, 3), 1 / 3)
    nan_pred = pred.copy()
    nan_pred[1, 2, 3, 0] = np.nan
    with pytest.raises(PctpError, match="NaN"):
        compute_metrics(nan_pred, prob, gt)
    with pytest.raises(PctpError, match="do not sum to 1"):
        compute_metrics(pred, np.full((2, 3), 0.3), gt)
    with pytest.raises(PctpError, match="shape"):
        compute_metrics(pred, np.full((2, 4), 0.25), gt)
    with pytest.raises(PctpError, match="ground truth"):
        compute_metrics(pred, prob, np.zeros((2, 6, 2)))
