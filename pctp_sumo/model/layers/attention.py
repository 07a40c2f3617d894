"""QCNet's ``AttentionLayer`` over explicit edges, in plain PyTorch (no PyG).

Keys and values are ``W x_src + W_r r`` with ``r`` the embedded relative geometry of the edge; the
softmax runs over each destination's incoming edges (``scatter_reduce`` amax for stability, then
``index_add_``); a gated update, post-norm residuals and a 4H feed-forward follow. A destination with
no incoming edge aggregates zero.

Destinations may carry a **query axis** ``Q`` (the K modes of a decoder): ``x_dst`` is (N_dst, Q, H)
and every edge ``src → dst`` serves all ``Q`` queries of ``dst``. Key/value projections and edge
embeddings are therefore computed once per (source, agent) pair instead of once per mode, which is
where this implementation saves most of QCNet's decoder time. With ``Q > 1`` the attention itself
runs on each destination's edges laid out in a padded block (one fused kernel for all ``Q``
queries); with ``Q = 1`` (the encoder) per-edge products are cheaper. With ``edge_index=None`` the
layer is dense self-attention among the ``Q`` queries of each destination (mode ↔ mode).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pctp_sumo.model.layers.dropout import Dropout
from pctp_sumo.model.layers.linear import Linear, cpu_bf16_autocast


def segment_softmax(scores: torch.Tensor, index: torch.Tensor, num_segments: int) -> torch.Tensor:
    """Softmax of ``scores`` (E, ...) over the edges sharing the same ``index`` (E,)."""
    shape = (num_segments,) + scores.shape[1:]
    idx = index.view(-1, *([1] * (scores.dim() - 1))).expand_as(scores)
    amax = scores.new_full(shape, float("-inf")).scatter_reduce(0, idx, scores, "amax", include_self=True)
    e = (scores - amax.index_select(0, index)).exp()
    denom = scores.new_zeros(shape).index_add_(0, index, e)
    return e / (denom.index_select(0, index) + 1e-16)


EdgeSlots = tuple[torch.Tensor, torch.Tensor, int]  # edge_slots' (slot, counts, width)


def edge_slots(dst: torch.Tensor, n_dst: int) -> EdgeSlots:
    """Each edge's position among the edges of its destination (0, 1, … in edge order), each
    destination's in-degree (N_dst,), and the largest in-degree (at least 1)."""
    counts = torch.bincount(dst, minlength=n_dst)
    if dst.numel() == 0:
        return dst, counts, 1
    order = torch.argsort(dst, stable=True)
    starts = counts.cumsum(0) - counts
    slot = torch.empty_like(dst)
    slot[order] = torch.arange(len(dst), device=dst.device) - starts[dst[order]]
    return slot, counts, max(int(counts.max()), 1)


def fused_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None, dropout_p: float
) -> torch.Tensor:
    """``F.scaled_dot_product_attention``, in float32 on CPU even under bf16 autocast: the CPU
    kernel's bf16 forward + backward is ~7× slower than its float32 one at the decoder's shapes
    (762 × 4 heads × 36 × 16: 192 against 27.5 ms on 2 cores, ``docs/performance.md``),
    and these products are a small part of the FLOPs."""
    if q.device.type == "cpu" and cpu_bf16_autocast():
        with torch.autocast("cpu", enabled=False):
            return F.scaled_dot_product_attention(
                q.float(), k.float(), v.float(), attn_mask=mask, dropout_p=dropout_p
            )
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout_p)


class AttentionLayer(nn.Module):
    def __init__(
        self, hidden_dim: int, num_heads: int, dropout: float, bipartite: bool, has_pos_emb: bool
    ) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = hidden_dim // num_heads
        self.has_pos_emb = has_pos_emb
        self.scale = self.head_dim**-0.5
        inner = self.head_dim * num_heads
        self.to_q = Linear(hidden_dim, inner)
        self.to_k = Linear(hidden_dim, inner, bias=False)
        self.to_v = Linear(hidden_dim, inner)
        if has_pos_emb:
            self.to_k_r = Linear(hidden_dim, inner, bias=False)
            self.to_v_r = Linear(hidden_dim, inner)
        self.to_s = Linear(hidden_dim, inner)
        self.to_g = Linear(inner + hidden_dim, inner)
        self.to_out = Linear(inner, hidden_dim)
        self.attn_drop = Dropout(dropout)
        self.ff_mlp = nn.Sequential(
            Linear(hidden_dim, hidden_dim * 4),
            nn.ReLU(inplace=True),
            Dropout(dropout),
            Linear(hidden_dim * 4, hidden_dim),
        )
        self.norm_src = nn.LayerNorm(hidden_dim)
        self.norm_dst = nn.LayerNorm(hidden_dim) if bipartite else self.norm_src
        self.norm_r = nn.LayerNorm(hidden_dim) if has_pos_emb else None
        self.attn_postnorm = nn.LayerNorm(hidden_dim)
        self.ff_prenorm = nn.LayerNorm(hidden_dim)
        self.ff_postnorm = nn.LayerNorm(hidden_dim)
        self.bipartite = bipartite

    def keys_values(
        self, x_src: torch.Tensor, r: torch.Tensor | None, edge_index: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-edge keys and values (E, H). They depend only on the sources and the edges, so a
        decoder running the same layer several times (recurrent passes) computes them once."""
        xs = self.norm_src(x_src)
        src = edge_index[0]
        k = self.to_k(xs).index_select(0, src)
        v = self.to_v(xs).index_select(0, src)
        if self.has_pos_emb:
            rn = self.norm_r(r)
            k = k + self.to_k_r(rn)
            v = v + self.to_v_r(rn)
        # per-edge products and sums stay in float32 under bf16 autocast (only the projections drop)
        return k.float(), v.float()

    def _edge_attention(
        self,
        q: torch.Tensor,
        k: torch.Tensor,
        v: torch.Tensor,
        dst: torch.Tensor,
        n_dst: int,
        slots: EdgeSlots | None = None,
    ) -> torch.Tensor:
        """Attention as per-edge products: q (N_dst, Q, h, d), k/v (E, H) → (N_dst, Q, h, d).
        ``slots`` is not used (the per-edge form needs no layout); it takes the padded form's."""
        h, d = self.num_heads, self.head_dim
        q = q.index_select(0, dst)  # (E, Q, h, d)
        sim = (q * k.view(-1, 1, h, d)).sum(-1) * self.scale  # (E, Q, h)
        attn = self.attn_drop(segment_softmax(sim, dst, n_dst))
        msg = attn.unsqueeze(-1) * v.view(-1, 1, h, d)
        return msg.new_zeros(n_dst, q.shape[1], h, d).index_add_(0, dst, msg)

    def _padded_attention(
        self,
        q: torch.Tensor,
        k: torch.Tensor,
        v: torch.Tensor,
        dst: torch.Tensor,
        n_dst: int,
        slots: EdgeSlots | None = None,
    ) -> torch.Tensor:
        """The same attention with each destination's edges laid out in a padded (N_dst, D, ·) block,
        D its largest in-degree, so that the Q queries of a destination meet its keys in one batched
        matmul (one fused kernel) instead of Q-fold per-edge copies. Padding has key 0, value 0 and
        is masked out; a destination with no edge attends to its padding only, which aggregates
        zero, as the per-edge form does. ``slots``: ``edge_slots(dst, n_dst)`` when the caller has
        them (its width is read back from the device once per edge set, not once per layer)."""
        h, d = self.num_heads, self.head_dim
        slot, counts, width = edge_slots(dst, n_dst) if slots is None else slots
        k_pad = k.new_zeros(n_dst, width, h, d).index_put_((dst, slot), k.view(-1, h, d))
        v_pad = v.new_zeros(n_dst, width, h, d).index_put_((dst, slot), v.view(-1, h, d))
        # slots past a row's in-degree are padding; rows without any edge keep all slots (zero
        # values) so that their softmax stays finite
        has = (torch.arange(width, device=dst.device) < counts.unsqueeze(1)) | (counts == 0).unsqueeze(1)
        mask = torch.zeros(n_dst, 1, 1, width, dtype=q.dtype, device=q.device).masked_fill(
            ~has.view(n_dst, 1, 1, width), float("-inf")
        )
        p = self.attn_drop.p if self.training else 0.0
        out = fused_attention(
            q.transpose(1, 2), k_pad.transpose(1, 2), v_pad.transpose(1, 2), mask, p
        )  # (N_dst, h, Q, d)
        return out.transpose(1, 2)

    def forward(
        self,
        x_dst: torch.Tensor,
        x_src: torch.Tensor | None = None,
        r: torch.Tensor | None = None,
        edge_index: torch.Tensor | None = None,
        kv: tuple[torch.Tensor, torch.Tensor] | None = None,
        slots: EdgeSlots | None = None,
    ) -> torch.Tensor:
        """``x_dst`` (N_dst, H) or (N_dst, Q, H); ``x_src`` (N_src, H) (None: self-attention over
        ``x_dst``); ``r`` (E, H) edge embeddings; ``edge_index`` (2, E) rows (source, destination);
        ``kv``: keys/values from ``keys_values`` for these sources and edges (then ``x_src`` and
        ``r`` are not used); ``slots``: ``edge_slots`` of ``edge_index``'s destinations, if known."""
        squeeze = x_dst.dim() == 2
        n_dst, hidden = x_dst.shape[0], x_dst.shape[-1]
        n_q = 1 if squeeze else x_dst.shape[1]
        h, d = self.num_heads, self.head_dim
        # every token-wise op runs on a 2-D (N_dst·Q, H) view: a Linear on a 3-D input returns a
        # view, and the in-place ReLU on it makes autograd copy the whole 4H gradient back (+40 %
        # on the feed-forward of the per-pivot queries)
        x = x_dst.reshape(n_dst * n_q, hidden)
        xd = self.norm_dst(x)
        if edge_index is None:  # dense self-attention among the Q queries of each destination
            # one fused kernel (scale 1/sqrt(d), softmax, dropout on the weights) instead of einsums
            q, k, v = (
                f(xd).view(n_dst, n_q, h, d).transpose(1, 2) for f in (self.to_q, self.to_k, self.to_v)
            )
            p = self.attn_drop.p if self.training else 0.0
            agg = fused_attention(q, k, v, None, p).transpose(1, 2)
        else:
            if kv is None:
                # self-attention over edges: the sources are the destinations' first (only) query
                src = x.view(n_dst, n_q, hidden)[:, 0] if x_src is None else x_src
                kv = self.keys_values(src, r, edge_index)
            k, v = kv
            q = self.to_q(xd).float().view(n_dst, n_q, h, d)
            if n_q > 1:
                agg = self._padded_attention(q, k, v, edge_index[1], n_dst, slots)
            else:
                agg = self._edge_attention(q, k, v, edge_index[1], n_dst)
        agg = agg.reshape(n_dst * n_q, h * d)
        g = torch.sigmoid(self.to_g(torch.cat([agg, xd], dim=-1)))
        out = self.to_out(agg + g * (self.to_s(xd) - agg))
        x = x + self.attn_postnorm(out)
        x = x + self.ff_postnorm(self.ff_mlp(self.ff_prenorm(x)))
        return x.view_as(x_dst)
