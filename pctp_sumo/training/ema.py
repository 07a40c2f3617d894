"""Exponential moving average of a model's weights (``train.ema``): after every optimizer step,
``avg ← decay · avg + (1 − decay) · weights`` for every floating-point tensor of the state dict
(buffers included; integer buffers are copied). The average starts as the weights at step 0, so early
on it leans on the initialisation; with decay d it averages over about 1 / (1 − d) steps.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


class WeightAverage:
    """The running average of ``model``'s state dict, kept as detached tensors on its device."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = decay
        self.avg = {k: v.detach().clone() for k, v in model.state_dict().items()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        for k, v in model.state_dict().items():
            a = self.avg[k]
            if a.is_floating_point():
                a.mul_(self.decay).add_(v.detach(), alpha=1.0 - self.decay)
            else:
                a.copy_(v)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.avg

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for k, v in state.items():
            self.avg[k].copy_(v)

    @contextlib.contextmanager
    def swapped_in(self, model: torch.nn.Module) -> Iterator[None]:
        """``model`` holds the average inside the block and its own weights again after it."""
        raw = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.avg)
        try:
            yield
        finally:
            model.load_state_dict(raw)
