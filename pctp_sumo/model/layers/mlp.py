"""QCNet's ``MLPLayer`` (Linear → LayerNorm → ReLU → Linear) and its weight initialisation."""

from __future__ import annotations

from torch import nn


class MLPLayer(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int, output_dim: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(input_dim, hidden_dim),
            nn.LayerNorm(hidden_dim),
            nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, output_dim),
        )

    def forward(self, x):
        return self.mlp(x)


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
