"""Loss balance by gradient norm (``[train] loss_balance = "grad_norm"``).

Every ``balance_every`` optimizer steps, each loss term (``pctp_sumo.model.losses.loss_terms``, with
its fixed weight) is backpropagated alone to the shared encoder's parameters, and the L2 norm g_t of
its gradient there is measured. The multiplier that would give every term the same encoder gradient
is m*_t = G / g_t, with G the geometric mean of the g_t (so the m*_t have geometric mean 1 and the
loss keeps its overall scale). The multipliers the loss uses follow m*_t as an exponential moving
average in log space (``BALANCE_RATE`` of the log-ratio per measurement), because one batch's norms
are noisy (up to 5x between batches at the same step).

Why: with fixed weights the terms' encoder gradients differ by 13-32x after warm-up, depending on
the horizon (``benchmarks/bench_grad_balance.py``), and no single fixed weight balances every horizon;
the encoder is then trained by whichever term is largest. This is GradNorm's target (Chen et al.,
ICML 2018) without its learned weights and with equal target norms (its α = 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import torch

from pctp_sumo.data.batch import Batch
from pctp_sumo.training import distributed as D
from pctp_sumo.training.precision import autocast, to_float32

BALANCE_RATE = 0.5  # share of log(m*_t / m_t) applied per measurement
MAX_MULTIPLIER = 100.0  # a term whose gradient vanishes (e.g. nothing valid) cannot take the loss over


def encoder_params(model: torch.nn.Module) -> list[torch.nn.Parameter]:
    return [p for p in model.encoder.parameters() if p.requires_grad]


def encoder_grads(model: torch.nn.Module, terms: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Each term's gradient on ``model.encoder``'s parameters, flattened into one vector (the graph
    is kept for the caller)."""
    params = encoder_params(model)
    out = {}
    for name, value in terms.items():
        if value.requires_grad:
            grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
            out[name] = torch.cat(
                [(g if g is not None else torch.zeros_like(p)).reshape(-1) for g, p in zip(grads, params)]
            )
    return out


def encoder_grad_norms(model: torch.nn.Module, terms: Mapping[str, torch.Tensor]) -> dict[str, float]:
    """Each term's gradient norm on ``model.encoder``'s parameters (the graph is kept for the caller)."""
    return {name: float(torch.linalg.vector_norm(g)) for name, g in encoder_grads(model, terms).items()}


@dataclass
class LossBalance:
    """The per-term multipliers (1 until the first measurement) and their update."""

    multipliers: dict[str, float] = field(default_factory=dict)
    # each term's encoder gradient norm with the multipliers the loss had at the last measurement
    last_norms: dict[str, float] = field(default_factory=dict)

    def weights(self) -> dict[str, float]:
        return dict(self.multipliers)

    def update(self, norms: Mapping[str, float]) -> None:
        """Move the multipliers toward equal encoder gradients, from the terms' norms at fixed weights."""
        live = {k: v for k, v in norms.items() if v > 0 and math.isfinite(v)}
        if len(live) < 2:
            return
        self.last_norms = {k: v * self.multipliers.get(k, 1.0) for k, v in live.items()}
        log_g = {k: math.log(v) for k, v in live.items()}
        log_mean = sum(log_g.values()) / len(log_g)
        cap = math.log(MAX_MULTIPLIER)
        for k, lg in log_g.items():
            old = math.log(self.multipliers.get(k, 1.0))
            new = old + BALANCE_RATE * ((log_mean - lg) - old)
            self.multipliers[k] = math.exp(min(cap, max(-cap, new)))

    def spread(self) -> float:
        """Largest / smallest weighted encoder gradient at the last measurement (nan before one)."""
        v = list(self.last_norms.values())
        return max(v) / min(v) if len(v) > 1 else math.nan

    def state_dict(self) -> dict[str, dict[str, float]]:
        return {"multipliers": dict(self.multipliers), "last_norms": dict(self.last_norms)}

    def load_state_dict(self, state: Mapping[str, Mapping[str, float]]) -> None:
        self.multipliers = dict(state.get("multipliers", {}))
        self.last_norms = dict(state.get("last_norms", {}))


def measure_balance(
    model: torch.nn.Module,
    balance: LossBalance,
    batch: Batch,
    precision: str,
    info: D.DistInfo,
    scaler: torch.amp.GradScaler | None = None,
) -> None:
    """Each loss term's encoder gradient norm on this batch (its own forward, outside DDP and
    compilation, so that no gradient is accumulated or synchronised). With several processes the
    gradients are averaged before the norm is taken, as DDP averages the step's: the norm is then
    the whole batch's, and every process applies the same update.

    With an enabled ``scaler`` (fp16) each term is backpropagated times its scale, as the step's loss
    is (fp16's small gradients would underflow to zero otherwise), and its gradient divided by it
    again: the norms are those of the unscaled gradients. A scale that overflows gives non-finite
    norms, which ``LossBalance.update`` leaves out."""
    with autocast(info.device, precision):
        pred = model(batch)
    terms = model.loss_terms(batch, to_float32(pred))
    scale = (
        scaler.scale(torch.ones((), device=info.device))
        if scaler is not None and scaler.is_enabled()
        else None
    )
    if scale is not None:
        terms = {k: v * scale for k, v in terms.items()}
    grads = encoder_grads(model, terms)
    if scale is not None:
        grads = {k: g / scale for k, g in grads.items()}
    keys = sorted(grads)
    mean = D.all_reduce_sum(info, torch.stack([grads[k] for k in keys])) / info.world_size
    balance.update({k: float(torch.linalg.vector_norm(g)) for k, g in zip(keys, mean)})
