"""QCNet's ``FourierEmbedding``: learnable-frequency Fourier features of each continuous input.

For each scalar ``x_i``: ``[cos 2πf x_i, sin 2πf x_i, x_i]`` → its own ``Linear → LN → ReLU → Linear``;
the per-input results are summed, categorical embeddings added, then ``LN → ReLU → Linear``.

Two autograd functions keep the (inputs × rows × bands) tensors few. ``fourier_features`` builds
the feature matrix with cos and sin written into it (no concatenation) and a backward that reuses
them (d cos = −sin, d sin = cos), where autograd's chain would recompute both and make six passes.
Outside autocast, ``_FourierFirstLayer`` goes further: each input's first ``Linear`` is applied to
cos and sin directly, so the feature matrix is never built, and the second layers' outputs are
summed in place. At ``paper`` width the agent encoder's edge embeddings are the largest matmuls of a
step (3 × 125,741 pl2a edges per batch of 4: one embedding's forward + backward is ~86 GFLOP).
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


class _FourierFirstLayer(torch.autograd.Function):
    """Per input d: ``[cos φ, sin φ, c] @ W_dᵀ + b_d`` with φ = c ω_d, as matmuls on contiguous cos
    and sin (the (D, R, 2F + 1) feature matrix is never built). One ``mm`` per input, not ``bmm``:
    on CPU a float32 ``bmm`` of 3 × 125,741 × 64 by 64 × 128 took 152 ms against ~16 ms per input
    for ``mm`` (2 threads)."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, c: torch.Tensor, omega: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor
    ) -> torch.Tensor:
        bands = omega.shape[1]
        phase = c.unsqueeze(-1) * omega.unsqueeze(1)  # (D, R, F)
        cos = phase.cos()
        sin = phase.sin_()
        w_cos, w_sin, w_c = weight[..., :bands], weight[..., bands : 2 * bands], weight[..., 2 * bands]
        h = torch.addcmul(bias.unsqueeze(1), c.unsqueeze(-1), w_c.unsqueeze(1))  # (D, R, H)
        for d in range(c.shape[0]):
            h[d].addmm_(cos[d], w_cos[d].t()).addmm_(sin[d], w_sin[d].t())
        ctx.save_for_backward(c, omega, weight, cos, sin)
        return h

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        c, omega, weight, cos, sin = ctx.saved_tensors
        bands = omega.shape[1]
        grad = grad.contiguous()
        w_cos, w_sin, w_c = weight[..., :bands], weight[..., bands : 2 * bands], weight[..., 2 * bands]
        g_c = g_omega = g_weight = g_bias = None
        if ctx.needs_input_grad[2]:
            g_weight = torch.empty_like(weight)
            for d in range(c.shape[0]):
                g_t = grad[d].t()  # (H, R)
                torch.mm(g_t, cos[d], out=g_weight[d, :, :bands])
                torch.mm(g_t, sin[d], out=g_weight[d, :, bands : 2 * bands])
                torch.mv(g_t, c[d], out=g_weight[d, :, 2 * bands])
        if ctx.needs_input_grad[3]:
            g_bias = grad.sum(1)
        if ctx.needs_input_grad[0] or ctx.needs_input_grad[1]:
            # d/dφ of cos · g_cos + sin · g_sin = −sin · g_cos + cos · g_sin
            g_phase = torch.empty_like(cos)
            for d in range(c.shape[0]):
                torch.mm(grad[d], w_sin[d], out=g_phase[d])
            g_phase.mul_(cos)
            for d in range(c.shape[0]):
                g_phase[d].addcmul_(grad[d] @ w_cos[d], sin[d], value=-1.0)
            if ctx.needs_input_grad[1]:  # Σ_rows g_φ c
                g_omega = torch.bmm(c.unsqueeze(1), g_phase).squeeze(1)
            if ctx.needs_input_grad[0]:  # g_φ · ω + g_h · w_c
                g_c = torch.bmm(g_phase, omega.unsqueeze(-1)).squeeze(-1)
                g_c += torch.bmm(grad, w_c.unsqueeze(-1)).squeeze(-1)
        return g_c, g_omega, g_weight, g_bias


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
            x = self._embed_inputs(continuous)
            if categorical:
                x = x + torch.stack(categorical).sum(0)
        return self.to_out(x)

    def _embed_inputs(self, continuous: torch.Tensor) -> torch.Tensor:
        """Σ_d mlp_d(features of input d), (R, D) → (R, H)."""
        c = continuous.t()  # input-major (D, R): each input's rows are one contiguous matrix
        if torch.is_autocast_enabled(continuous.device.type):
            # autocast casts each Linear (and pads its rows on CPU); in-place accumulation would
            # mix precisions, so the per-input modules run as they are
            x = fourier_features(c, self.freqs.weight)
            # unbind: one stacked gradient in the backward, not one zero-filled copy of x per input
            return sum(mlp(xi) for xi, mlp in zip(x.unbind(0), self.mlps))
        first = [mlp[0] for mlp in self.mlps]
        h = _FourierFirstLayer.apply(
            c.contiguous(),
            self.freqs.weight * (2 * math.pi),
            torch.stack([lin.weight for lin in first]),
            torch.stack([lin.bias for lin in first]),
        )  # (D, R, H)
        # the second layers' outputs are summed in place into one matrix, their biases added once
        last = [mlp[3] for mlp in self.mlps]
        x = None
        for h_d, mlp, lin in zip(h.unbind(0), self.mlps, last):
            a = mlp[2](mlp[1](h_d))  # LayerNorm, ReLU
            if x is None:
                x = torch.addmm(torch.stack([lin.bias for lin in last]).sum(0), a, lin.weight.t())
            else:
                x = x.addmm_(a, lin.weight.t())
        return x
