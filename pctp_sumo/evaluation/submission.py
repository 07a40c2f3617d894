"""Predictions in the ``av2`` ``ChallengeSubmission`` Parquet format (single-agent: the focal track).

One row per (scenario, track, mode) with the columns of
``av2.datasets.motion_forecasting.eval.submission.SUBMISSION_COL_NAMES``: ``scenario_id`` (string),
``track_id`` (string), ``probability`` (float64), ``predicted_trajectory_x`` / ``_y`` (list of F
float64, metres, **map frame**). Rows are sorted by scenario id, then by probability, descending.

Two things ``ChallengeSubmission.from_parquet`` needs that a model does not guarantee:
- the probabilities of a scenario sum to 1 (``np.isclose``): we renormalise in float64;
- no exact ties between probabilities of one scenario: its sort is not stable, so tied modes could be
  read back in another order. Tied rows get ``1e-9``-sized offsets (by mode order) before
  renormalising, which moves no metric by more than ~1e-8.

``ChallengeSubmission`` checks that trajectories have 60 steps (the AV2 horizon). We write whatever
horizon the model has; only 60-step files load in ``av2`` itself (``read_submission`` reads any).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pctp_sumo.errors import PctpError
from pctp_sumo.fileio import atomic_path
from pctp_sumo.metrics.av2 import check_predictions

COLUMNS = ("scenario_id", "track_id", "probability", "predicted_trajectory_x", "predicted_trajectory_y")
TIE_EPS = 1e-9


@dataclass(frozen=True)
class SubmissionArrays:
    """A submission as arrays: S scenarios (one track each), K modes, F steps, map frame, metres."""

    scenario_ids: list[str]
    track_ids: list[str]
    loc: np.ndarray  # (S, K, F, 2) float64
    prob: np.ndarray  # (S, K) float64, each row sums to 1, descending


def untie_probabilities(prob: np.ndarray) -> np.ndarray:
    """Float64 probabilities that sum to 1 per row and have no exact ties within a row.

    Rows without ties are only renormalised. In a row with ties, mode j (in descending-probability
    order, stable) gets ``TIE_EPS * (K - 1 - rank_j)`` added, so the order is strict and the stable
    sort order (ties to the lower mode index) is kept.
    """
    p = np.asarray(prob, dtype=np.float64)
    p = p / p.sum(axis=1, keepdims=True)
    order = np.argsort(-p, axis=1, kind="stable")
    sorted_p = np.take_along_axis(p, order, axis=1)
    tied = (np.diff(sorted_p, axis=1) >= 0).any(axis=1)
    if tied.any():
        k = p.shape[1]
        bump = np.zeros_like(p)
        np.put_along_axis(bump, order, TIE_EPS * np.arange(k - 1, -1, -1, dtype=np.float64)[None], axis=1)
        p[tied] = p[tied] + bump[tied]
        p[tied] /= p[tied].sum(axis=1, keepdims=True)
    return p


def write_submission(
    path: str | Path, scenario_ids: list[str], track_ids: list[str], loc: np.ndarray, prob: np.ndarray
) -> Path:
    """Write a single-agent submission (one track per scenario) atomically; returns the path.

    ``loc`` is (S, K, F, 2) in the map frame; ``prob`` (S, K). NaN trajectories, probabilities that do
    not sum to one, a repeated scenario id or mismatched lengths raise PctpError.
    """
    path = Path(path)
    loc = np.asarray(loc, dtype=np.float64)
    prob = np.asarray(prob, dtype=np.float64)
    check_predictions(loc, prob, source=str(path))
    s, k, f, _ = loc.shape
    if len(scenario_ids) != s or len(track_ids) != s:
        raise PctpError(
            f"{path}: {len(scenario_ids)} scenario ids and {len(track_ids)} track ids for {s} predictions"
        )
    if len(set(scenario_ids)) != s:
        raise PctpError(f"{path}: a scenario appears twice; a submission holds one focal track per scenario")
    p = untie_probabilities(prob)
    by_scenario = np.argsort(np.asarray(scenario_ids, dtype=object), kind="stable")
    order = np.argsort(-p, axis=1, kind="stable")[by_scenario]  # (S, K) modes, descending
    rows = np.repeat(by_scenario, k)
    modes = order.reshape(-1)
    xy = loc[rows, modes]  # (S*K, F, 2)
    table = pa.table(
        {
            "scenario_id": pa.array([scenario_ids[i] for i in rows], pa.string()),
            "track_id": pa.array([track_ids[i] for i in rows], pa.string()),
            "probability": pa.array(p[rows, modes], pa.float64()),
            "predicted_trajectory_x": pa.array(list(xy[:, :, 0]), pa.list_(pa.float64())),
            "predicted_trajectory_y": pa.array(list(xy[:, :, 1]), pa.list_(pa.float64())),
        }
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_submission(path: str | Path) -> SubmissionArrays:
    """Read a single-agent submission written by ``write_submission`` (or by av2, one track per
    scenario); every scenario must have the same number of modes and steps."""
    path = Path(path)
    try:
        table = pq.read_table(path, columns=list(COLUMNS))
    except (OSError, pa.ArrowException) as e:
        raise PctpError(f"{path}: not a readable submission Parquet file: {e}") from None
    sid = np.asarray(table.column("scenario_id").to_pylist(), dtype=object)
    tid = np.asarray(table.column("track_id").to_pylist(), dtype=object)
    prob = table.column("probability").to_numpy()
    xs = table.column("predicted_trajectory_x").to_pylist()
    ys = table.column("predicted_trajectory_y").to_pylist()
    keys, inverse, counts = np.unique(sid, return_inverse=True, return_counts=True)
    if len(set(counts.tolist())) != 1:
        raise PctpError(f"{path}: scenarios have different numbers of modes ({sorted(set(counts.tolist()))})")
    k = int(counts[0])
    order = np.lexsort((-prob, inverse))
    try:
        xy = np.stack([np.asarray(xs, np.float64), np.asarray(ys, np.float64)], axis=-1)[order]
    except ValueError:
        raise PctpError(f"{path}: trajectories have different lengths") from None
    tracks = tid[order].reshape(len(keys), k)
    if (tracks != tracks[:, :1]).any():
        raise PctpError(f"{path}: more than one track in a scenario; only single-agent files are read")
    return SubmissionArrays(
        scenario_ids=[str(x) for x in keys],
        track_ids=[str(x) for x in tracks[:, 0]],
        loc=xy.reshape(len(keys), k, xy.shape[1], 2),
        prob=prob[order].reshape(len(keys), k),
    )
