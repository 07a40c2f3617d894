"""QCNet's ``FourierEmbedding``: learnable-frequency Fourier features of each continuous input.

For each scalar ``x_i``: ``[cos 2πf x_i, sin 2πf x_i, x_i]`` → its own ``Linear → LN → ReLU → Linear``;
the per-input results are summed, categorical embeddings added, then ``LN → ReLU → Linear``.

The features are one autograd function (``fourier_features``): cos and sin are written straight into
the feature matrix (no concatenation), and the backward reuses them (d cos = −sin, d sin = cos) with
one product per element and a batched matmul for the frequencies' gradient, where autograd's chain
would recompute sin and cos and make more passes over the (inputs × rows × bands) tensor. At ``paper``
width the edge embeddings' features are the largest tensors of a step (3 × 125,741 edges × 129).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pctp_sumo.model.layers.linear import Linear


class _FourierFeatures(torch.autograd.Function):
    @staticmethod
    def forward(ctx, c: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        d, rows = c.shape
        bands = freqs.shape[1]
        omega = freqs * (2 * math.pi)  # (D, F) angular frequencies
        phase = c.unsqueeze(-1) * omega.unsqueeze(1)  # (D, R, F)
        out = c.new_empty(d, rows, 2 * bands + 1)
        torch.cos(phase, out=out[..., :bands])
        torch.sin(phase, out=out[..., bands : 2 * bands])
        out[..., 2 * bands] = c
        ctx.save_for_backward(c, omega, out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:  # type: ignore[override]
        c, omega, out = ctx.saved_tensors
        bands = omega.shape[1]
        cos, sin = out[..., :bands], out[..., bands : 2 * bands]
        # d/dphase of (cos, sin) · grad = −sin · g_cos + cos · g_sin
        g_phase = torch.addcmul(grad[..., bands : 2 * bands] * cos, grad[..., :bands], sin, value=-1.0)
        g_c = g_freqs = None
        if ctx.needs_input_grad[1]:  # Σ_rows g_phase · 2π c, as (D, 1, R) @ (D, R, F)
            g_freqs = torch.bmm(c.unsqueeze(1), g_phase).squeeze(1) * (2 * math.pi)
        if ctx.needs_input_grad[0]:
            g_c = torch.bmm(g_phase, omega.unsqueeze(-1)).squeeze(-1) + grad[..., 2 * bands]
        return g_c, g_freqs


def fourier_features(c: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:
    """``c`` (D, R): R rows of each of D inputs; ``freqs`` (D, F) → (D, R, 2F + 1) features
    ``[cos 2πf c, sin 2πf c, c]`` per input and row, in float32 at least (float64 stays)."""
    dtype = torch.promote_types(torch.promote_types(c.dtype, freqs.dtype), torch.float32)
    return _FourierFeatures.apply(c.to(dtype), freqs.to(dtype))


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
            x = fourier_features(continuous.t(), self.freqs.weight)
            # unbind: one stacked gradient in the backward, not one zero-filled copy of x per input
            x = sum(mlp(xi) for xi, mlp in zip(x.unbind(0), self.mlps))
            if categorical:
                x = x + torch.stack(categorical).sum(0)
        return self.to_out(x)
