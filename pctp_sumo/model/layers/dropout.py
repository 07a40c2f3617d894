"""``nn.Dropout`` whose CPU forward + backward takes a third of ``F.dropout``'s time.

On CPU, ``F.dropout`` draws its mask with ``bernoulli_``, one Mersenne-Twister draw and a float
compare per element: 16 ms for a 20,000 × 128 tensor on 2 cores, about 40 times the multiply that
applies it, and ~6 % of a ``paper`` training step (batch 4). Here one 64-bit draw feeds four mask
elements: each 16-bit lane of the word, masked to its low 15 bits (``random_`` leaves the word's top
bit 0), is kept when it is at least ``round(p · 2^15)``. So an element is dropped with probability
``round(p · 2^15) / 2^15``, within 1.6e-5 of ``p`` (0.1 → 0.100006), independently of the others,
from the default generator (``torch.manual_seed`` repeats it). On other devices ``F.dropout``'s
fused kernel is used.

Measured against ``F.dropout`` (forward + backward): ``docs/performance.md``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LANE_BITS = 15
LANE_VALUES = 1 << LANE_BITS
LANES_PER_WORD = 4  # 16-bit lanes of an int64


def drop_threshold(p: float) -> int:
    """Lanes below this (of ``LANE_VALUES``) are dropped: P(drop) = threshold / 2^15 ≈ ``p``."""
    return round(p * LANE_VALUES)


def keep_mask(shape: torch.Size | tuple[int, ...], p: float, device: torch.device) -> torch.Tensor:
    """A float32 tensor of ``shape``: 1 with probability 1 − ``drop_threshold(p)`` / 2^15, else 0."""
    n = math.prod(shape)
    words = torch.empty(-(-n // LANES_PER_WORD), dtype=torch.int64, device=device).random_()
    lanes = words.view(torch.int16)[:n] & (LANE_VALUES - 1)
    # a float mask, not a bool one: at 3.4 M elements on 2 cores, ``x * bool_mask`` took 8.2 ms and
    # converting the bool mask to float 2.3 ms, against 0.9 ms for int16 → float plus an in-place
    # compare, and 0.8 ms for the float product
    return lanes.float().ge_(drop_threshold(p)).view(shape)


def dropout(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Dropout with probability ``p`` (kept elements scaled by 1 / (1 − p)); identity when not
    training or ``p`` = 0."""
    if not training or p == 0.0:
        return x
    if x.device.type != "cpu" or p >= 1.0:
        return F.dropout(x, p, True)
    # the scale matches the quantised keep probability, so E[output] = x exactly; autograd saves
    # only the mask for the backward (grad · mask)
    scale = LANE_VALUES / (LANE_VALUES - drop_threshold(p))
    return x * keep_mask(x.shape, p, x.device).mul_(scale).to(x.dtype)


class Dropout(nn.Dropout):
    """``nn.Dropout`` (same ``p``, no state) with the cheaper CPU mask of ``dropout``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dropout(x, self.p, self.training)
