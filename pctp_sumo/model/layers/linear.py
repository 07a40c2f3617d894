"""``nn.Linear`` with its rows padded to a few sizes under CPU bf16 autocast.

On CPU, bf16 matmuls run in oneDNN, which builds (JIT-compiles) a kernel for every new matrix shape:
a 27,432 × 64 × 256 product takes 5.6 ms on a new shape and 1.0 ms on a seen one
(``docs/performance.md``, 2 cores; fp32 MKL builds nothing). The row count of every
token-wise layer is the batch's number of agents, edges or queries, new in every batch, and a step
makes ~900 matmuls, so without padding a bf16 step spends seconds building kernels. Padding the
rows up to one of 4 sizes per octave (at most 25 % more rows) makes the shapes repeat, and the
kernels are built once per size. Rows are independent, so the real rows' outputs are unchanged.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

UNPADDED_ROWS = 256  # below this a matrix is cheap whatever its kernel costs


def padded_rows(rows: int) -> int:
    """``rows`` rounded up to one of 4 sizes per octave (``rows`` itself up to ``UNPADDED_ROWS``)."""
    if rows <= UNPADDED_ROWS:
        return rows
    step = 1 << (rows.bit_length() - 3)
    return -(-rows // step) * step


def cpu_bf16_autocast() -> bool:
    """Whether the code runs inside CPU autocast to bf16 (the only low precision CPU autocast has here)."""
    return torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16


class Linear(nn.Linear):
    """``nn.Linear`` (same parameters and state dict) that pads a 2-D input's rows to
    ``padded_rows`` under CPU bf16 autocast and returns the real rows."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2 and x.device.type == "cpu" and cpu_bf16_autocast():
            rows = x.shape[0]
            padded = padded_rows(rows)
            if padded != rows:
                return super().forward(F.pad(x, (0, 0, 0, padded - rows)))[:rows]
        return super().forward(x)
