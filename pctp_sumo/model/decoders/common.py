"""What every attention decoder shares: the mode-query context (QCNet decoder graphs), the decoupled
attention block, the trajectory/pivot embedding and the Laplace parameterisations.

Each query belongs to agent n at its pose at the last observed step (map frame). Its context:
- t2m: the agent's own encoded history tokens within the last ``num_t2m_steps`` steps;
- pl2m: polygons within ``pl2m_radius``; a2m: other agents (valid at the last encoded step) within
  ``a2m_radius``, both around the agent's current position — never around predicted pivots (the
  reference code builds them once, exactly as QCNet's decoder does). Graphs and edge embeddings are
  built once per forward and shared by all blocks; edges are per agent and serve all K mode queries
  of that agent. PCTP's ``pivot_context = "pivot"`` replaces the map (and agent) graphs of its
  trajectory block by per-query graphs around each query's pivot (``pivot_context.py``).

Only agents valid at the last observed step get queries (``ModeContext.query``): the others have no
target (QCNet's predict mask), so decoding them is work the loss throws away. Decoders return their
outputs for those agents; ``Prediction.scattered`` puts them back on the batch's agent axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.encoder import SceneEncoding
from pctp_sumo.model.layers.attention import AttentionLayer, EdgeSlots, edge_slots
from pctp_sumo.model.layers.fourier import FourierEmbedding
from pctp_sumo.model.layers.graph import radius_edges, relative_features
from pctp_sumo.model.layers.mlp import MLPLayer

MIN_SCALE = 0.1  # added to every Laplace scale (QCNet)


@dataclass
class ModeContext:
    query: torch.Tensor  # (Q,) indices of the agents that get mode queries (valid at the last step)
    num_agents: int  # N, the batch's agents
    x_t: torch.Tensor  # (N·T, H) history tokens
    x_pl: torch.Tensor  # (M, H)
    x_a: torch.Tensor  # (N, H) agent tokens at the last encoded step
    e_t2m: torch.Tensor
    r_t2m: torch.Tensor
    e_pl2m: torch.Tensor
    r_pl2m: torch.Tensor
    e_a2m: torch.Tensor
    r_a2m: torch.Tensor
    # per-query graphs (pivot context): edges end at each flat query (agent·Q + query), not at the agent
    pl2m_per_query: bool = False
    a2m_per_query: bool = False
    # each edge set's (slot, in-degree, largest in-degree), laid out once for every pass and layer of
    # the padded attention (None: per-query graphs, whose layers attend per edge)
    s_t2m: EdgeSlots | None = None
    s_pl2m: EdgeSlots | None = None
    s_a2m: EdgeSlots | None = None


class ContextBuilder(nn.Module):
    """Builds the decoder graphs and embeds their relative geometry (QCNet's r_t2m/pl2m/a2m_emb)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, f = cfg.hidden_dim, cfg.num_freq_bands
        self.cfg = cfg
        self.r_t2m_emb = FourierEmbedding(4, h, f)
        self.r_pl2m_emb = FourierEmbedding(3, h, f)
        self.r_a2m_emb = FourierEmbedding(3, h, f)

    def forward(self, b: Batch, enc: SceneEncoding) -> ModeContext:
        cfg = self.cfg
        n, t, h = enc.x_a.shape
        query = b.agent_valid[:, -1].nonzero().squeeze(1)
        pos_a, head_a = b.agent_position[:, -1], b.agent_heading[:, -1]
        pos_m, head_m, batch_m = pos_a[query], head_a[query], b.agent_batch[query]
        last = b.num_history - 1
        recent = enc.steps > last - cfg.num_t2m_steps
        ok = enc.valid[query] & recent.unsqueeze(0)
        nq = len(query)
        agent_of = torch.arange(nq, device=ok.device).unsqueeze(1).expand(nq, t)
        tok = query.unsqueeze(1) * t + torch.arange(t, device=ok.device)
        e_t2m = torch.stack([tok[ok], agent_of[ok]])
        src, dst = e_t2m
        flat_pos, flat_head = enc.pos.reshape(-1, 2), enc.heading.reshape(-1)
        rel = relative_features(flat_pos[src], flat_head[src], pos_m[dst], head_m[dst])
        dt = (enc.steps.repeat(n)[src] - last).to(rel.dtype)
        r_t2m = self.r_t2m_emb(torch.cat([rel, dt.unsqueeze(-1)], dim=-1))

        e_pl2m = radius_edges(
            b.polygon_position,
            b.polygon_batch,
            pos_m,
            batch_m,
            cfg.pl2m_radius,
            cfg.max_neighbors,
            bounds=b.group_bounds(b.max_polygons, b.max_agents),  # queries: at most a scene's agents
        )
        src, dst = e_pl2m
        r_pl2m = self.r_pl2m_emb(
            relative_features(b.polygon_position[src], b.polygon_orientation[src], pos_m[dst], head_m[dst])
        )
        e_a2m = radius_edges(
            pos_a,
            b.agent_batch,
            pos_m,
            batch_m,
            cfg.a2m_radius,
            cfg.max_neighbors,
            exclude_self=True,
            mask_src=enc.valid[:, -1],
            dst_self=query,
            bounds=b.group_bounds(b.max_agents, b.max_agents),
        )
        src, dst = e_a2m
        r_a2m = self.r_a2m_emb(relative_features(pos_a[src], head_a[src], pos_m[dst], head_m[dst]))
        return ModeContext(
            query=query,
            num_agents=n,
            x_t=enc.x_a.reshape(n * t, h),
            x_pl=enc.x_pl,
            x_a=enc.x_a[:, -1],
            e_t2m=e_t2m,
            r_t2m=r_t2m,
            e_pl2m=e_pl2m,
            r_pl2m=r_pl2m,
            e_a2m=e_a2m,
            r_a2m=r_a2m,
            s_t2m=edge_slots(e_t2m[1], len(query)),
            s_pl2m=edge_slots(e_pl2m[1], len(query)),
            s_a2m=edge_slots(e_a2m[1], len(query)),
        )


class ModeBlock(nn.Module):
    """Decoupled attention: ``num_dec_layers`` × (mode→history, mode→map, mode→agent), then mode↔mode."""

    def __init__(self, cfg: ModelConfig, num_layers: int | None = None) -> None:
        super().__init__()
        h, heads, p = cfg.hidden_dim, cfg.num_heads, cfg.dropout
        num_layers = cfg.num_dec_layers if num_layers is None else num_layers
        layers = lambda: nn.ModuleList(  # noqa: E731
            AttentionLayer(h, heads, p, bipartite=True, has_pos_emb=True) for _ in range(num_layers)
        )
        self.t2m, self.pl2m, self.a2m = layers(), layers(), layers()
        self.m2m = AttentionLayer(h, heads, p, bipartite=False, has_pos_emb=False)

    def keys_values(self, ctx: ModeContext) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Keys/values of every cross-attention layer for this context, computed once per forward
        and reused by each pass of the block (only the queries change between passes)."""
        out = []
        for t2m, pl2m, a2m in zip(self.t2m, self.pl2m, self.a2m):
            out.append(t2m.keys_values(ctx.x_t, ctx.r_t2m, ctx.e_t2m))
            out.append(pl2m.keys_values(ctx.x_pl, ctx.r_pl2m, ctx.e_pl2m))
            out.append(a2m.keys_values(ctx.x_a, ctx.r_a2m, ctx.e_a2m))
        return out

    def forward(
        self, m: torch.Tensor, ctx: ModeContext, kv: list[tuple[torch.Tensor, torch.Tensor]] | None = None
    ) -> torch.Tensor:
        """``m`` (N, K, H) mode queries → (N, K, H); ``kv`` from ``keys_values(ctx)``."""
        kv = self.keys_values(ctx) if kv is None else kv
        flat = lambda x, per_query: x.reshape(-1, x.shape[-1]) if per_query else x  # noqa: E731
        for i, (t2m, pl2m, a2m) in enumerate(zip(self.t2m, self.pl2m, self.a2m)):
            m = t2m(m, edge_index=ctx.e_t2m, kv=kv[3 * i], slots=ctx.s_t2m)
            pl2m_slots = None if ctx.pl2m_per_query else ctx.s_pl2m
            a2m_slots = None if ctx.a2m_per_query else ctx.s_a2m
            m = pl2m(
                flat(m, ctx.pl2m_per_query), edge_index=ctx.e_pl2m, kv=kv[3 * i + 1], slots=pl2m_slots
            ).view_as(m)
            m = a2m(
                flat(m, ctx.a2m_per_query), edge_index=ctx.e_a2m, kv=kv[3 * i + 2], slots=a2m_slots
            ).view_as(m)
        return self.m2m(m)


class PointSequenceEmbedder(nn.Module):
    """QCNet's ``y_emb`` + ``traj_emb``: Fourier features of each (x, y) in the agent frame, a GRU over
    the points in temporal order from a learnable initial state; the last hidden state is the query."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h = cfg.hidden_dim
        self.y_emb = FourierEmbedding(2, h, cfg.num_freq_bands)
        self.gru = nn.GRU(h, h, batch_first=True)
        self.h0 = nn.Parameter(torch.zeros(1, 1, h))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """``points`` (N, K, P, 2) → (N, K, H)."""
        n, k, p, _ = points.shape
        e = self.y_emb(points.reshape(-1, 2)).view(n * k, p, -1)
        # The GRU runs in float32 with autocast off, whatever the precision: CUDA autocast sends RNNs to
        # cuDNN in fp16 even when its dtype is bf16 (ATen's cudnn/AutocastRNN.cpp hard-codes kHalf),
        # and bf16 runs have no gradient scaler for fp16's narrow range. It is a small part of a step
        # (P points of N·K sequences, one layer).
        with torch.autocast(points.device.type, enabled=False):
            _, last = self.gru(e.float(), self.h0.expand(1, n * k, -1).contiguous())
        return last.view(n, k, -1)


def _gain(x: torch.Tensor, gain: float, metric_grad: bool) -> torch.Tensor:
    """``x · gain``; with ``metric_grad`` the backward passes the gradient through unscaled."""
    if gain == 1.0:
        return x
    if metric_grad:
        return x + (x * (gain - 1.0)).detach()
    return x * gain


def cumulative_laplace(
    raw_loc: torch.Tensor,
    raw_scale: torch.Tensor,
    segment: int | None = None,
    gain: float = 1.0,
    metric_grad: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, K, T, 2) raw outputs → locations as running sums of displacements and scales as running
    sums of ``ELU+1`` plus ``MIN_SCALE``; with ``segment``, both sums restart every ``segment`` steps.
    ``gain`` multiplies every displacement and scale increment (pivots ``Δ`` steps apart); with
    ``metric_grad`` only in the forward pass, so the gradient reaching the raw outputs (and whatever
    computed them) is that of outputs in metres, whatever the gain."""
    n, k, t, _ = raw_loc.shape
    # Running sums in float32 whatever the autocast: a bf16 sum of 60-120 steps keeps 8 mantissa bits,
    # i.e. ~0.25 m at 50 m from the origin, and the losses compare positions far finer than that.
    raw_loc, raw_scale = raw_loc.float(), raw_scale.float()
    step_loc = _gain(raw_loc, gain, metric_grad)
    step_scale = _gain(F.elu(raw_scale, alpha=1.0) + 1.0, gain, metric_grad)
    if segment is None:
        return step_loc.cumsum(-2), step_scale.cumsum(-2) + MIN_SCALE
    shape = (n, k, t // segment, segment, 2)
    loc = step_loc.reshape(shape).cumsum(-2).reshape(n, k, t, 2)
    scale = step_scale.reshape(shape).cumsum(-2).reshape(n, k, t, 2) + MIN_SCALE
    return loc, scale


class Refiner(nn.Module):
    """QCNet's refinement: embed the detached proposal, one block, residual locs, fresh scales, π."""

    def __init__(self, cfg: ModelConfig, horizon: int) -> None:
        super().__init__()
        h = cfg.hidden_dim
        self.horizon = horizon
        self.block = ModeBlock(cfg)
        self.to_loc = MLPLayer(h, h, horizon * 2)
        self.to_scale = MLPLayer(h, h, horizon * 2)

    def forward(
        self, loc: torch.Tensor, ctx: ModeContext, embedder: PointSequenceEmbedder
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``embedder`` is the decoder's point-sequence embedder (shared with its pivot stage)."""
        n, k = loc.shape[:2]
        base = loc.detach()
        m = self.block(embedder(base), ctx)
        loc_ref = base + self.to_loc(m).view(n, k, self.horizon, 2)
        scale_ref = F.elu(self.to_scale(m).view(n, k, self.horizon, 2), alpha=1.0) + 1.0 + MIN_SCALE
        return loc_ref, scale_ref, m
