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

    def scattered(self, rows: torch.Tensor, num_agents: int) -> Prediction:
        """This prediction, made for the agents ``rows`` only, on an axis of ``num_agents`` agents:
        the others get locations 0, scales 1 and logits 0 (the loss masks them; nothing scores them)."""
        if len(rows) == num_agents:
            return self

        def put(x: torch.Tensor, fill: float) -> torch.Tensor:
            return x.new_full((num_agents, *x.shape[1:]), fill).index_copy(0, rows, x)

        pair = lambda lp: (put(lp[0], 0.0), put(lp[1], 1.0))  # noqa: E731
        return Prediction(
            loc=put(self.loc, 0.0),
            scale=put(self.scale, 1.0),
            pi=put(self.pi, 0.0),
            pivots=[pair(p) for p in self.pivots],
            propose=None if self.propose is None else pair(self.propose),
        )
