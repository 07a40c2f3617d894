"""QCNet's ``FourierEmbedding``: learnable-frequency Fourier features of each continuous input.

For each scalar ``x_i``: ``[cos 2πf x_i, sin 2πf x_i, x_i]`` → its own ``Linear → LN → ReLU → Linear``;
the per-input results are summed, categorical embeddings added, then ``LN → ReLU → Linear``.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class FourierEmbedding(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int, num_freq_bands: int) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.freqs = nn.Embedding(input_dim, num_freq_bands) if input_dim > 0 else None
        self.mlps = nn.ModuleList(
            nn.Sequential(
                nn.Linear(num_freq_bands * 2 + 1, hidden_dim),
                nn.LayerNorm(hidden_dim),
                nn.ReLU(inplace=True),
                nn.Linear(hidden_dim, hidden_dim),
            )
            for _ in range(input_dim)
        )
        self.to_out = nn.Sequential(
            nn.LayerNorm(hidden_dim), nn.ReLU(inplace=True), nn.Linear(hidden_dim, hidden_dim)
        )

    def forward(
        self, continuous: torch.Tensor | None = None, categorical: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        """``continuous``: (..., input_dim); ``categorical``: embeddings (..., H) to add."""
        if continuous is None or self.input_dim == 0:
            if not categorical:
                raise ValueError("FourierEmbedding needs continuous or categorical inputs")
            x = torch.stack(categorical).sum(0)
        else:
            x = continuous.unsqueeze(-1) * self.freqs.weight * (2 * math.pi)
            x = torch.cat([x.cos(), x.sin(), continuous.unsqueeze(-1)], dim=-1)
            x = sum(mlp(x[..., i, :]) for i, mlp in enumerate(self.mlps))
            if categorical:
                x = x + torch.stack(categorical).sum(0)
        return self.to_out(x)
