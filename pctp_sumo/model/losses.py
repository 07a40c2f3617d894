"""Losses (paper §3.4; the reference code's terms), all in the agent frame, masked by ``batch.target_valid``
(QCNet's predict mask: agents valid at the last observed step, per future step).

- **WTA.** With pivots: k* = argmin_k Σ_levels Σ_j valid·‖μ^l_{k,j} − y‖₂ (reference: all levels);
  without: k* = argmin_k Σ_t valid·‖ŷ_{k,t} − y_t‖₂ on the proposal (QCNet) or the trajectory.
  The same k* selects the mode of every regression term.
- **Regression.** Laplace NLL ``log 2b + |y − μ|/b`` summed over x, y; reduced per index (time step or
  pivot) as a mean over the agents valid there, then a mean over indices (QCNet).
  With ``nll_scale_power`` p > 0 (default 1) each coordinate's NLL is weighted by its detached
  scale^p (β-NLL).
- **Pivot weights.** ``paper``: level l weighted Δ_l/T_f (1, ½, ⅙ for (1, 2, 6)); ``reference``:
  0.75·P_l/P_max (what the reference code hard-codes: 0.75·[1/6, 1/3, 1] for (1, 2, 6), so every
  pivot weighs the same whatever its level); ``uniform``: 1 per level; each times ``pivot_loss_scale``.
- **Classification.** Mixture NLL of the endpoint under the detached final locations/scales,
  −logsumexp_k(log softmax π_k − NLL_k), mean over agents whose last future step is valid; weight
  ``pivot_beta`` for decoders with pivots (PCTP), ``beta`` for the others.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F

from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.pivots import PivotLayout
from pctp_sumo.model.prediction import Prediction

EPS_SCALE = 1e-6


def laplace_nll(
    loc: torch.Tensor, scale: torch.Tensor, target: torch.Tensor, scale_power: float = 0.0
) -> torch.Tensor:
    """(..., 2) → (...): NLL summed over coordinates; scales clamped at 1e-6 without cutting the
    gradient (straight-through clamp, as QCNet).

    ``scale_power`` p > 0 weights each coordinate's NLL by its detached scale to the power p (the
    β-NLL of Seitzer et al., ICLR 2022, for a Laplace): its location gradient is then
    sign(μ − y)·b^(p−1), so p = 1 gives every term an L1 gradient in metres, whatever its scales,
    instead of one that grows as 1/b where the predictions are sharp."""
    b = scale + (scale.clamp(min=EPS_SCALE) - scale).detach()
    nll = torch.log(2 * b) + (target - loc).abs() / b
    if scale_power:
        nll = nll * b.detach().pow(scale_power)
    return nll.sum(-1)


def index_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(N, T) values and mask → mean over T of (sum over valid agents / their count, 0 if none)."""
    m = mask.to(values.dtype)
    return ((values * m).sum(0) / m.sum(0).clamp(min=1.0)).mean()


def wta_mode(
    locs: list[torch.Tensor], targets: list[torch.Tensor], masks: list[torch.Tensor]
) -> torch.Tensor:
    """k* (N,) minimising Σ over the given (N, K, T, 2) predictions of valid L2 distances."""
    cost = 0.0
    for loc, y, mask in zip(locs, targets, masks):
        dist = torch.linalg.vector_norm(loc.detach() - y.unsqueeze(1), dim=-1)  # (N, K, T)
        cost = cost + (dist * mask.unsqueeze(1)).sum(-1)
    return cost.argmin(-1)


def take_mode(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    return x[torch.arange(len(k), device=x.device), k]


def mixture_nll(
    loc: torch.Tensor, scale: torch.Tensor, pi: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Endpoint mixture NLL: loc/scale (N, K, 2), pi logits (N, K), target (N, 2), mask (N,)."""
    nll = laplace_nll(loc, scale, target.unsqueeze(1))  # (N, K)
    per_agent = -torch.logsumexp(F.log_softmax(pi, dim=-1) - nll, dim=-1)
    m = mask.to(per_agent.dtype)
    return (per_agent * m).sum() / m.sum().clamp(min=1.0)


def pivot_level_weights(layout: PivotLayout, kind: str, scale: float = 1.0) -> tuple[float, ...]:
    """Each level's loss weight: ``scale`` × (Δ_l/T_f for ``paper``, 0.75·P_l/P_max for ``reference``,
    1 for ``uniform``)."""
    if kind == "paper":
        return tuple(scale * d / layout.horizon for d in layout.intervals)
    if kind == "uniform":
        return tuple(scale for _ in layout.schedule)
    p_max = max(layout.schedule)
    return tuple(scale * 0.75 * p / p_max for p in layout.schedule)


def loss_terms(
    cfg: ModelConfig, layout: PivotLayout | None, batch: Batch, pred: Prediction
) -> dict[str, torch.Tensor]:
    """Named, weighted terms: ``pivot_<l>`` (level l, 1 = coarsest), ``traj_propose`` (before
    refinement, if any), ``traj`` (final trajectory), ``cls`` (weighted mixture NLL)."""
    y, valid = batch.target, batch.target_valid
    terms: dict[str, torch.Tensor] = {}
    power = cfg.nll_scale_power
    if pred.pivots:
        idx = [layout.index_tensor(level, y.device) for level in range(layout.num_levels)]
        ys = [y[:, i] for i in idx]
        ms = [valid[:, i] for i in idx]
        best = wta_mode([loc for loc, _ in pred.pivots], ys, ms)
        weights = pivot_level_weights(layout, cfg.pivot_loss_weights, cfg.pivot_loss_scale)
        for level, ((loc, scale), yl, ml, w) in enumerate(zip(pred.pivots, ys, ms, weights)):
            nll = laplace_nll(take_mode(loc, best), take_mode(scale, best), yl, power)
            terms[f"pivot_{level + 1}"] = w * index_mean(nll, ml)
    else:
        first = pred.propose[0] if pred.propose is not None else pred.loc
        best = wta_mode([first], [y], [valid])
    if pred.propose is not None:
        loc, scale = pred.propose
        terms["traj_propose"] = index_mean(
            laplace_nll(take_mode(loc, best), take_mode(scale, best), y, power), valid
        )
    terms["traj"] = index_mean(
        laplace_nll(take_mode(pred.loc, best), take_mode(pred.scale, best), y, power), valid
    )
    # PCTP has a classification weight of its own: the value that balances its gradients (4) makes
    # the QCNet-style decoder worse (see ModelConfig, "Loss balance").
    cls_weight = cfg.pivot_beta if pred.pivots else cfg.beta
    terms["cls"] = cls_weight * mixture_nll(
        pred.loc[:, :, -1].detach(), pred.scale[:, :, -1].detach(), pred.pi, y[:, -1], valid[:, -1]
    )
    return terms


def compute_loss(
    cfg: ModelConfig,
    layout: PivotLayout | None,
    batch: Batch,
    pred: Prediction,
    multipliers: Mapping[str, float] | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total loss (sum of ``loss_terms``, each times its ``multipliers`` entry if any: the training
    loop's loss balance) and each term before that multiplier, detached, for logging (0-d tensors
    on the loss's device: the caller reads them back in one go)."""
    terms = loss_terms(cfg, layout, batch, pred)
    m = multipliers or {}
    total = sum(v * m.get(k, 1.0) for k, v in terms.items())
    return total, {name: v.detach() for name, v in terms.items()}
