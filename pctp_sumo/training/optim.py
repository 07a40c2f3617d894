"""The optimizer's pieces: AdamW parameter groups, the learning-rate schedule, gradient clipping."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from pctp_sumo.training.config import TrainConfig, total_steps
from pctp_sumo.training.schedule import cooldown_steps, cosine_lambda, wsd_lambda

__all__ = ["clip_gradients", "cosine_lambda", "lr_lambda", "param_groups"]

_DECAY_MODULES = (torch.nn.Linear, torch.nn.GRU, torch.nn.LSTM, torch.nn.RNN, torch.nn.MultiheadAttention)


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups as QCNet's: decay on Linear/GRU/attention weights, none on biases, norms,
    embeddings (Fourier frequencies included) and free parameters such as learnt initial states."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if not p.requires_grad:
                continue
            (decay if isinstance(module, _DECAY_MODULES) and "weight" in name else no_decay).append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def lr_lambda(t: TrainConfig, steps_per_epoch: int):
    """The run's per-step multiplier of ``train.lr`` (``pctp_sumo.training.schedule``)."""
    if t.schedule == "wsd":
        start = t.branch_step or None
        return wsd_lambda(t.warmup_steps, start, cooldown_steps(t.branch_step, t.cooldown_fraction))
    return cosine_lambda(total_steps(t, steps_per_epoch), t.warmup_steps)


def clip_gradients(model: torch.nn.Module, t: TrainConfig, history: list[float]) -> tuple[float, float]:
    """Clip the global gradient norm at ``grad_clip``, or at the ``grad_clip_quantile`` of the finite
    norms in ``history`` (the run's steps so far; this step's is appended); neither set: no clip
    (limit inf). Returns (norm, limit)."""
    norm, limit = clip_gradients_on_device(model, t, history)
    return float(norm), limit


def clip_gradients_on_device(
    model: torch.nn.Module, t: TrainConfig, history: list[float]
) -> tuple[torch.Tensor, float]:
    """``clip_gradients`` with the norm left on the device (a 0-d tensor): at a fixed ``grad_clip``
    nothing is read back; the quantile needs each step's norm on the host."""
    params = [p for p in model.parameters() if p.grad is not None]
    total = torch.nn.utils.get_total_norm([p.grad for p in params])
    if t.grad_clip_quantile > 0:
        norm = float(total)
        if math.isfinite(norm):  # an fp16 overflow step (skipped by the scaler) is no scale to keep
            history.append(norm)
        limit = float(np.quantile(history, t.grad_clip_quantile)) if history else math.inf
    else:
        limit = t.grad_clip if t.grad_clip > 0 else math.inf
    if limit < math.inf:
        torch.nn.utils.clip_grads_with_norm_(params, limit, total)
    return total, limit
