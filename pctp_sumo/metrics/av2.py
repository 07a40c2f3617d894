"""Argoverse 2 motion-forecasting metrics, vectorised over scenarios.

Conventions (the AV2 leaderboard's, as its ``av2.evaluation.forecasting`` code computes them; tested
against the ``av2`` package's own per-actor functions):

1. **Top-K by probability, renormalised.** Per row (one scored agent, usually the focal track of one
   scenario) keep the K most probable modes (ties broken by the lower mode index) and divide their
   probabilities by their sum. K = 1 is the single most probable mode. A model with fewer than K modes
   is scored on all of its modes.
2. **Best mode by final-step error**: ``k* = argmin_k FDE_k`` among the top K (ties: lower rank).
3. ``minFDE_K = FDE[k*]``; ``minADE_K = ADE[k*]``, the ADE **of the endpoint-best mode** (what the
   leaderboard and QCNet report). ``minADE_any_K = min_k ADE_k`` is given beside it, for codebases that
   report that instead.
4. ``MR_K``: the fraction of rows with ``FDE[k*] > miss_threshold`` (strict, 2.0 m).
5. ``brier_minFDE_K = FDE[k*] + (1 - p[k*])**2`` with p renormalised over the top K.
6. Means over rows.

Missing ground truth (``valid`` False at some steps; never the case for AV2 focal tracks): ADE is the
mean over valid steps, FDE is taken at the **last valid step**, and rows with no valid step are left
out of every mean. With all steps valid this is exactly the av2 definition.

Units: metres, in whatever frame ``pred`` and ``gt`` share (the metrics are rigid-motion invariant,
so agent frame and map frame give the same numbers).

Horizon cuts (``metrics_by_horizon``) evaluate the first ``c`` steps as if the horizon were ``c``:
the final step is the last valid step before ``c`` and the best mode is **re-selected** at each cut.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.errors import PctpError

MISS_THRESHOLD_M = 2.0
DEFAULT_KS = (1, 6)
METRIC_NAMES = ("minADE", "minFDE", "brier_minFDE", "MR", "minADE_any")
# Probability sums further than this from 1 are an error; float32 softmax is within ~1e-6.
PROB_SUM_TOL = 1e-3


def _as_numpy(x: Any, dtype: type) -> np.ndarray:
    """numpy or torch (any device) in, a numpy array of ``dtype`` out."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


@dataclass(frozen=True)
class RowMetrics:
    """Per-row metrics at one K: each array has shape (S,). ``scored`` is False for rows with no valid
    ground-truth step; their other entries are NaN (``miss`` False) and they count in no mean."""

    k: int
    ade: np.ndarray  # ADE of the endpoint-best mode, metres
    fde: np.ndarray  # FDE of the endpoint-best mode, metres
    brier_fde: np.ndarray  # fde + (1 - p*)^2
    miss: np.ndarray  # bool, fde > miss threshold
    ade_any: np.ndarray  # min over the top-K modes of ADE, metres
    best_mode: np.ndarray  # int64 index into the original mode axis
    scored: np.ndarray  # bool

    def values(self, name: str) -> np.ndarray:
        return {
            "minADE": self.ade,
            "minFDE": self.fde,
            "brier_minFDE": self.brier_fde,
            "MR": self.miss.astype(np.float64),
            "minADE_any": self.ade_any,
        }[name]

    def mean(self, rows: np.ndarray | None = None) -> dict[str, float]:
        """``{minADE_K, minFDE_K, brier_minFDE_K, MR_K, minADE_any_K}`` over the scored rows (of a
        boolean/index selection ``rows`` if given); NaN if no row is scored."""
        sel = self.scored if rows is None else self.scored & _row_mask(rows, len(self.scored))
        n = int(sel.sum())
        return {
            f"{m}_{self.k}": float(self.values(m)[sel].mean()) if n else float("nan") for m in METRIC_NAMES
        }


def _row_mask(rows: np.ndarray, n: int) -> np.ndarray:
    rows = np.asarray(rows)
    if rows.dtype == bool:
        return rows
    mask = np.zeros(n, dtype=bool)
    mask[rows] = True
    return mask


def check_predictions(pred: np.ndarray, prob: np.ndarray, source: str = "predictions") -> None:
    """Raise PctpError for shapes that do not match, NaN/inf, or probabilities that are negative or do
    not sum to one per row (within ``PROB_SUM_TOL``)."""
    if pred.ndim != 4 or pred.shape[-1] != 2:
        raise PctpError(f"{source}: trajectories must have shape (S, K, F, 2), got {pred.shape}")
    if prob.shape != pred.shape[:2]:
        raise PctpError(f"{source}: probabilities have shape {prob.shape}, expected {pred.shape[:2]}")
    bad = ~np.isfinite(pred.reshape(len(pred), -1)).all(axis=1)
    if bad.any():
        raise PctpError(
            f"{source}: {int(bad.sum())} rows have NaN/inf trajectories (first: row {bad.argmax()})"
        )
    if not np.isfinite(prob).all() or (prob < 0).any():
        raise PctpError(f"{source}: probabilities must be finite and non-negative")
    sums = prob.sum(axis=1)
    off = np.abs(sums - 1.0) > PROB_SUM_TOL
    if off.any():
        i = int(off.argmax())
        raise PctpError(
            f"{source}: probabilities of {int(off.sum())} rows do not sum to 1"
            f" (row {i} sums to {sums[i]:.6f})"
        )


def _prepare(
    pred: Any, prob: Any, gt: Any, valid: Any | None, check: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (per-step L2 errors (S, M, F), prob (S, M), valid (S, F)), all validated."""
    pred = _as_numpy(pred, np.float64)
    prob = _as_numpy(prob, np.float64)
    gt = _as_numpy(gt, np.float64)
    if check:
        check_predictions(pred, prob)
    if gt.shape != (pred.shape[0],) + pred.shape[2:]:
        raise PctpError(f"ground truth has shape {gt.shape}, expected {(pred.shape[0],) + pred.shape[2:]}")
    valid = np.ones(gt.shape[:2], dtype=bool) if valid is None else _as_numpy(valid, bool)
    if valid.shape != gt.shape[:2]:
        raise PctpError(f"valid mask has shape {valid.shape}, expected {gt.shape[:2]}")
    if check and not np.isfinite(gt[valid]).all():
        raise PctpError("ground truth has NaN/inf at steps marked valid")
    return _distances(pred, gt), prob, valid


def _distances(pred: np.ndarray, gt: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """(S, M, F) L2 errors, ``sqrt(dx² + dy²)`` as np.linalg.norm (av2's compute_ade/fde) computes them.

    In chunks of scenarios: the temporaries then stay in cache, ~3x faster at validation-set sizes
    than whole-array arithmetic (bit-identical results).
    """
    out = np.empty(pred.shape[:3], dtype=np.float64)
    for i in range(0, len(pred), chunk):
        d = pred[i : i + chunk] - gt[i : i + chunk, None]
        d *= d
        np.sqrt(d[..., 0] + d[..., 1], out=out[i : i + chunk])
    return out


def _rows_from_distances(
    dist: np.ndarray, prob: np.ndarray, valid: np.ndarray, k: int, miss_threshold: float
) -> RowMetrics:
    """Core of every metric: (S, M, F) per-step errors → per-row metrics at K = ``k``."""
    s, m, f = dist.shape
    k_eff = min(k, m)
    # Stable sort on -p: ties go to the lower mode index, so results do not depend on the sort algorithm.
    top = np.argsort(-prob, axis=1, kind="stable")[:, :k_eff]  # (S, k)
    p_top = np.take_along_axis(prob, top, axis=1)
    p_top = p_top / p_top.sum(axis=1, keepdims=True)

    n_valid = valid.sum(axis=1)  # (S,)
    scored = n_valid > 0
    last = np.where(scored, f - 1 - np.argmax(valid[:, ::-1], axis=1), 0)
    # ADE/FDE of every mode first, then gather the top K: gathering (S, M) is cheaper than (S, M, F).
    if valid.all():  # the AV2 case: plain means, bit-identical to av2's np.mean
        ade_all = dist.mean(axis=2)
    else:
        ade_all = np.where(valid[:, None], dist, 0.0).sum(axis=2) / np.maximum(n_valid, 1)[:, None]
    fde_all = np.take_along_axis(dist, last[:, None, None], axis=2)[:, :, 0]  # (S, M)
    ade_k = np.take_along_axis(ade_all, top, axis=1)
    fde_k = np.take_along_axis(fde_all, top, axis=1)
    best = np.argmin(fde_k, axis=1)  # first minimum = most probable among equals
    rows = np.arange(s)
    fde = fde_k[rows, best]
    ade = ade_k[rows, best]
    p_best = p_top[rows, best]
    nan = np.where(scored, 0.0, np.nan)
    return RowMetrics(
        k=k,
        ade=ade + nan,
        fde=fde + nan,
        brier_fde=fde + (1.0 - p_best) ** 2 + nan,
        miss=(fde > miss_threshold) & scored,
        ade_any=ade_k.min(axis=1) + nan,
        best_mode=top[rows, best],
        scored=scored,
    )


def row_metrics(
    pred: Any,
    prob: Any,
    gt: Any,
    valid: Any | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    miss_threshold: float = MISS_THRESHOLD_M,
    check: bool = True,
) -> dict[int, RowMetrics]:
    """Per-row metrics for each K (for breakdowns by behaviour or object type).

    Args:
        pred: (S, M, F, 2) predicted positions, metres. numpy or torch.
        prob: (S, M) mode probabilities, each row summing to 1.
        gt: (S, F, 2) ground-truth positions, same frame as ``pred``.
        valid: (S, F) bool, ground truth present; None means all present.
        check: validate NaN and probability sums (PctpError on failure).
    """
    dist, prob, valid = _prepare(pred, prob, gt, valid, check)
    return {k: _rows_from_distances(dist, prob, valid, k, miss_threshold) for k in ks}


def compute_metrics(
    pred: Any,
    prob: Any,
    gt: Any,
    valid: Any | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    miss_threshold: float = MISS_THRESHOLD_M,
    check: bool = True,
) -> dict[str, float]:
    """Dataset-level AV2 metrics: ``minADE_K, minFDE_K, brier_minFDE_K, MR_K, minADE_any_K`` for each K.

    Shapes and units as in ``row_metrics``; the module docstring gives the conventions.
    """
    out: dict[str, float] = {}
    for rows in row_metrics(pred, prob, gt, valid, ks, miss_threshold, check).values():
        out.update(rows.mean())
    return out


def horizon_cuts(horizon: int, step_hz: int = STEP_HZ) -> list[int]:
    """Cut lengths in steps: every whole second up to ``horizon``, plus ``horizon`` itself."""
    cuts = list(range(step_hz, horizon + 1, step_hz))
    if not cuts or cuts[-1] != horizon:
        cuts.append(horizon)
    return cuts


def row_metrics_by_horizon(
    pred: Any,
    prob: Any,
    gt: Any,
    valid: Any | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    cuts: Sequence[int] | None = None,
    miss_threshold: float = MISS_THRESHOLD_M,
    check: bool = True,
) -> dict[int, dict[int, RowMetrics]]:
    """``{cut_steps: {K: RowMetrics}}``: the first ``cut`` steps scored as a horizon of their own."""
    dist, prob, valid = _prepare(pred, prob, gt, valid, check)
    f = dist.shape[2]
    cuts = horizon_cuts(f) if cuts is None else list(cuts)
    for c in cuts:
        if not 1 <= c <= f:
            raise PctpError(f"horizon cut {c} is outside 1..{f} predicted steps")
    return {
        c: {k: _rows_from_distances(dist[:, :, :c], prob, valid[:, :c], k, miss_threshold) for k in ks}
        for c in cuts
    }


def metrics_by_horizon(
    pred: Any,
    prob: Any,
    gt: Any,
    valid: Any | None = None,
    ks: Sequence[int] = DEFAULT_KS,
    cuts: Sequence[int] | None = None,
    miss_threshold: float = MISS_THRESHOLD_M,
    check: bool = True,
) -> dict[int, dict[str, float]]:
    """``{cut_steps: compute_metrics(...)}`` for each cut (default: every second up to the horizon)."""
    by_cut = row_metrics_by_horizon(pred, prob, gt, valid, ks, cuts, miss_threshold, check)
    out: dict[int, dict[str, float]] = {}
    for c, per_k in by_cut.items():
        out[c] = {}
        for rows in per_k.values():
            out[c].update(rows.mean())
    return out
