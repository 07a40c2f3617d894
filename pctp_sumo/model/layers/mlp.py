"""QCNet's ``MLPLayer`` (Linear → LayerNorm → ReLU → Linear) and its weight initialisation."""

from __future__ import annotations

import torch
from torch import nn

from pctp_sumo.model.layers.linear import Linear


class MLPLayer(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int, output_dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            Linear(input_dim, hidden_dim),
            nn.LayerNorm(hidden_dim),
            nn.ReLU(inplace=True),
            Linear(hidden_dim, output_dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (..., input_dim) → (..., output_dim), run as one 2-D matrix (see ``tokenwise``)."""
        return tokenwise(self.mlp, x)


def tokenwise(f: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``f`` applied to the last axis of ``x`` through a 2-D (rows, features) view. A ``Linear`` on a
    3-D input returns a view, and an in-place ReLU on that view makes autograd copy the whole
    gradient back in the backward pass; on 2-D inputs neither happens."""
    if x.dim() == 2:
        return f(x)
    y = f(x.reshape(-1, x.shape[-1]))
    return y.view(*x.shape[:-1], y.shape[-1])


def init_weights(m: nn.Module) -> None:
    """QCNet's init: Xavier Linear weights, zero biases, N(0, 0.02) embeddings, GRU Xavier/orthogonal."""
    if isinstance(m, nn.Linear):
        nn.init.xavier_uniform_(m.weight)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.Embedding):
        nn.init.normal_(m.weight, mean=0.0, std=0.02)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)
    elif isinstance(m, nn.GRU):
        for name, param in m.named_parameters():
            if "weight_ih" in name:
                for w in param.chunk(3, 0):
                    nn.init.xavier_uniform_(w)
            elif "weight_hh" in name:
                for w in param.chunk(3, 0):
                    nn.init.orthogonal_(w)
            elif "bias" in name:
                nn.init.zeros_(param)
