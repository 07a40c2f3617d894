"""QCNet's ``FourierEmbedding``: learnable-frequency Fourier features of each continuous input.

For each scalar ``x_i``: ``[cos 2πf x_i, sin 2πf x_i, x_i]`` → its own ``Linear → LN → ReLU → Linear``;
the per-input results are summed, categorical embeddings added, then ``LN → ReLU → Linear``.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pctp_sumo.model.layers.linear import Linear


class FourierEmbedding(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int, num_freq_bands: int) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.freqs = nn.Embedding(input_dim, num_freq_bands) if input_dim > 0 else None
        self.mlps = nn.ModuleList(
            nn.Sequential(
                Linear(num_freq_bands * 2 + 1, hidden_dim),
                nn.LayerNorm(hidden_dim),
                nn.ReLU(inplace=True),
                Linear(hidden_dim, hidden_dim),
            )
            for _ in range(input_dim)
        )
        self.to_out = nn.Sequential(
            nn.LayerNorm(hidden_dim), nn.ReLU(inplace=True), Linear(hidden_dim, hidden_dim)
        )

    def forward(
        self, continuous: torch.Tensor | None = None, categorical: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        """``continuous``: (..., input_dim); ``categorical``: embeddings (..., H) to add."""
        if continuous is not None and self.input_dim == 0:
            continuous = None
        first = continuous if continuous is not None else (categorical[0] if categorical else None)
        if first is None:
            raise ValueError("FourierEmbedding needs continuous or categorical inputs")
        if first.dim() != 2:  # 2-D throughout (see ``tokenwise``)
            flat = None if continuous is None else continuous.reshape(-1, self.input_dim)
            cats = [c.reshape(-1, c.shape[-1]) for c in categorical] if categorical else None
            out = self.forward(flat, cats)
            return out.view(*first.shape[:-1], out.shape[-1])
        if continuous is None:
            x = torch.stack(categorical).sum(0)
        else:
            # input-major (input_dim, rows, 2F + 1): each input's features are one contiguous matrix
            c = continuous.t().unsqueeze(-1)
            x = c * self.freqs.weight.unsqueeze(1) * (2 * math.pi)
            x = torch.cat([x.cos(), x.sin(), c], dim=-1)
            # unbind: one stacked gradient in the backward, not one zero-filled copy of x per input
            x = sum(mlp(xi) for xi, mlp in zip(x.unbind(0), self.mlps))
            if categorical:
                x = x + torch.stack(categorical).sum(0)
        return self.to_out(x)
