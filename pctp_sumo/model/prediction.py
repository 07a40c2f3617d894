"""``Prediction``: what every model returns (agent frame at the last observed step, metres)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch


@dataclass
class Prediction:
    """``loc``/``scale`` (N, K, F, 2): final trajectories as Laplace locations and scales;
    ``pi`` (N, K): mode logits (softmax at evaluation); ``pivots``: per level, coarse to fine,
    ``(loc, scale)`` of shape (N, K, P_l, 2) ([] for methods without pivots); ``propose``: the
    trajectory before refinement when a refinement stage exists (it has its own loss term)."""

    loc: torch.Tensor
    scale: torch.Tensor
    pi: torch.Tensor
    pivots: list[tuple[torch.Tensor, torch.Tensor]] = field(default_factory=list)
    propose: tuple[torch.Tensor, torch.Tensor] | None = None
