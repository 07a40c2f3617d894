"""PCTP decoder (paper §3.2–3.3).

1. **Multi-scale pivot prediction.** Learnable mode queries pass through the pivot block once per
   level (weights tied across levels); a level-specific head emits that level's ``P_l`` pivots as
   cumulative displacements (and cumulative Laplace scales). With ``pivot_per_step`` each raw output
   is a displacement per future step, multiplied by the level's interval Δ_l, so pivot heads start at
   the output scale of trajectory heads; with ``pivot_grad = "metric"`` the gain acts in the forward
   pass only, so the pivot losses' gradient on the shared layers is that of metre-unit outputs (the
   plain gain multiplies it by Δ_l and lets the endpoint loss drown the others). Between levels, with
   ``pivot_reembed``, the level's detached pivots are embedded and fused into the query by a residual
   MLP (q^(l) = E_pivot(P^(l−1)) fused with the query); without it the query state just carries over
   (the reference code).
2. **Trajectory queries.** ``trajectory_query = "pivot"`` (§3.3): the starting points of the finest
   level's segments, p_0 (the current position, the origin of the agent frame) and the detached
   finest pivots p_1 … p_{P−1}, each get a query: Fourier features of (x_i, y_i) in the agent frame,
   of the displacement p_{i+1} − p_i to the pivot that ends the segment, and of the segment's start
   time, plus a projection of the detached pivot-stage mode query (without it p_0's query would be the
   same for every mode and agent). The K·P queries of an agent then attend to its history, the map and
   the other agents (decoupled attention, so p_0's query sees the agent's own motion), and to each
   other (the mode-to-mode attention, over all K·P queries); with ``pivot_context = "pivot"`` each
   query's map (and agent) context is that around its own pivot instead (``pivot_context.py``; the
   pivot stage keeps the agent-centred graphs). ``"reference"``: one query per mode, the
   GRU embedding of the detached finest pivots (the reference code).
3. **Pivot-guided trajectory.** The trajectory block runs once (``one_shot``) or ``num_propose_steps``
   times (``recurrent``, one chunk each). Per-pivot queries emit their own segment's per-step
   offsets (recurrent: the queries of chunk c's segments after pass c); the reference query emits a
   chunk of the whole horizon. Offsets are summed within each segment and added to the detached
   pivot that governs it (the origin for the first; ``PivotLayout.anchors``), and with
   ``segment_base = "interpolate"`` to the straight line from that pivot to the next.
4. **Refinement** (optional), as QCNet's; π from the last query (per-pivot: the mean over pivots).

Stop-gradients: the pivots and the pivot-stage query enter stages 2–3 only detached, so the
trajectory and classification losses never reach the pivot heads or the pivot block.
"""

from __future__ import annotations

import torch
from torch import nn

from pctp_sumo.constants import STEP_S
from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.decoders.common import (
    ContextBuilder,
    ModeBlock,
    PointSequenceEmbedder,
    Refiner,
    cumulative_laplace,
)
from pctp_sumo.model.decoders.pivot_context import PivotContextBuilder
from pctp_sumo.model.encoder import SceneEncoding
from pctp_sumo.model.layers.fourier import FourierEmbedding
from pctp_sumo.model.layers.linear import Linear
from pctp_sumo.model.layers.mlp import MLPLayer
from pctp_sumo.model.pivots import PivotLayout
from pctp_sumo.model.prediction import Prediction


class PctpDecoder(nn.Module):
    """``layout`` holds the levels actually predicted (all of the schedule, or only its finest level
    without multi-scale pivots; ``(1,)`` for endpoint completion)."""

    def __init__(self, cfg: ModelConfig, layout: PivotLayout) -> None:
        super().__init__()
        h = cfg.hidden_dim
        self.layout = layout
        self.num_modes = cfg.num_modes
        self.use_ptp = cfg.use_ptp
        self.pivot_per_step = cfg.pivot_per_step
        self.metric_grad = cfg.pivot_grad == "metric"
        self.per_pivot = cfg.trajectory_query == "pivot"
        self.horizon = layout.horizon
        self.num_chunks = cfg.num_propose_steps if cfg.trajectory_decoding == "recurrent" else 1
        self.context = ContextBuilder(cfg)
        self.pivot_context = PivotContextBuilder(cfg) if cfg.pivot_local else None
        self.mode_emb = nn.Embedding(cfg.num_modes, h)
        self.pivot_block = ModeBlock(cfg, cfg.num_pivot_layers)
        self.to_pivot_loc = nn.ModuleList(MLPLayer(h, h, p * 2) for p in layout.schedule)
        self.to_pivot_scale = nn.ModuleList(MLPLayer(h, h, p * 2) for p in layout.schedule)
        reembed = cfg.pivot_reembed and layout.num_levels > 1
        need_seq = reembed or cfg.refine or not self.per_pivot
        self.embedder = PointSequenceEmbedder(cfg) if need_seq else None
        self.pivot_fuse = MLPLayer(2 * h, h, h) if reembed else None
        if self.per_pivot:
            # (x_i, y_i, Δx to p_{i+1}, Δy to p_{i+1}, start time in s) of each segment's start pivot
            self.pivot_query_emb = FourierEmbedding(5, h, cfg.num_freq_bands)
            self.mode_to_pivot = Linear(h, h)
            out_steps = layout.segment_length
        else:
            out_steps = layout.horizon // self.num_chunks
        self.traj_block = ModeBlock(cfg)
        self.to_loc = MLPLayer(h, h, out_steps * 2)
        self.to_scale = MLPLayer(h, h, out_steps * 2)
        self.refiner = Refiner(cfg, layout.horizon) if cfg.refine else None
        self.to_pi = MLPLayer(h, h, 1)
        # future step → index into [origin, pivot_0, …, pivot_{P-1}] of its governing anchor
        self.register_buffer("anchor_index", torch.tensor(layout.anchors) + 1, persistent=False)
        # with "interpolate", step j of a segment (1-based) also adds j/Δ of the way to the next pivot
        seg = layout.segment_length
        frac = (torch.arange(layout.horizon) % seg + 1).float() / seg
        self.interpolate = cfg.segment_base == "interpolate"
        self.register_buffer("segment_fraction", frac.view(1, 1, -1, 1), persistent=False)

    def _pivots(self, ctx, n: int) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """Stage 1: every level's (loc, scale) and the last pivot-stage query (N, K, H)."""
        k = self.num_modes
        m = self.mode_emb.weight.unsqueeze(0).expand(n, -1, -1)
        pivots: list[tuple[torch.Tensor, torch.Tensor]] = []
        kv = self.pivot_block.keys_values(ctx)
        for level, p in enumerate(self.layout.schedule):
            if level > 0 and self.pivot_fuse is not None:
                emb = self.embedder(pivots[-1][0].detach())
                m = m + self.pivot_fuse(torch.cat([m, emb], dim=-1))
            m = self.pivot_block(m, ctx, kv)
            pivots.append(
                cumulative_laplace(
                    self.to_pivot_loc[level](m).view(n, k, p, 2),
                    self.to_pivot_scale[level](m).view(n, k, p, 2),
                    gain=float(self.layout.intervals[level]) if self.pivot_per_step else 1.0,
                    metric_grad=self.metric_grad,
                )
            )
        return pivots, m

    def _pivot_queries(self, finest: torch.Tensor, m_pivot: torch.Tensor) -> torch.Tensor:
        """(N, K, P, H) queries of the segments' start points p_0 … p_{P−1} (all inputs detached)."""
        n, k, p, _ = finest.shape
        starts = torch.cat([finest.new_zeros(n, k, 1, 2), finest[:, :, :-1]], dim=2)
        seg = self.layout.segment_length
        t0 = torch.arange(p, device=finest.device, dtype=finest.dtype) * (seg * STEP_S)
        feats = torch.cat([starts, finest - starts, t0.view(1, 1, p, 1).expand(n, k, p, 1)], dim=-1)
        q = self.pivot_query_emb(feats.reshape(-1, 5)).view(n, k, p, -1)
        return q + self.mode_to_pivot(m_pivot).unsqueeze(2)

    def _trajectory_per_pivot(self, ctx, finest: torch.Tensor, m_pivot: torch.Tensor):
        n, k, p, _ = finest.shape
        q = self._pivot_queries(finest, m_pivot).reshape(n, k * p, -1)
        per_chunk = p // self.num_chunks
        seg = self.layout.segment_length
        locs, scales = [], []
        kv = self.traj_block.keys_values(ctx)
        for c in range(self.num_chunks):
            q = self.traj_block(q, ctx, kv)
            mine = q.view(n, k, p, -1)[:, :, c * per_chunk : (c + 1) * per_chunk]
            locs.append(self.to_loc(mine).view(n, k, per_chunk * seg, 2))
            scales.append(self.to_scale(mine).view(n, k, per_chunk * seg, 2))
        return torch.cat(locs, dim=2), torch.cat(scales, dim=2), q.view(n, k, p, -1).mean(2)

    def _trajectory_reference(self, ctx, finest: torch.Tensor):
        n, k = finest.shape[:2]
        m = self.embedder(finest)
        chunk = self.horizon // self.num_chunks
        locs, scales = [], []
        kv = self.traj_block.keys_values(ctx)
        for _ in range(self.num_chunks):
            m = self.traj_block(m, ctx, kv)
            locs.append(self.to_loc(m).view(n, k, chunk, 2))
            scales.append(self.to_scale(m).view(n, k, chunk, 2))
        return torch.cat(locs, dim=2), torch.cat(scales, dim=2), m

    def forward(self, b: Batch, enc: SceneEncoding) -> Prediction:
        ctx = self.context(b, enc)
        n, k = len(ctx.query), self.num_modes
        pivots, m_pivot = self._pivots(ctx, n)
        finest = pivots[-1][0].detach()  # stop-gradient: pivots → queries and anchors
        if self.per_pivot:
            traj_ctx = ctx if self.pivot_context is None else self.pivot_context(b, enc, ctx, finest)[0]
            raw_loc, raw_scale, m = self._trajectory_per_pivot(traj_ctx, finest, m_pivot.detach())
        else:
            raw_loc, raw_scale, m = self._trajectory_reference(ctx, finest)
        if self.use_ptp:
            loc, scale = cumulative_laplace(raw_loc, raw_scale, segment=self.layout.segment_length)
            anchors = torch.cat([finest.new_zeros(n, k, 1, 2), finest], dim=2)
            start = anchors.index_select(2, self.anchor_index)
            loc = loc + start
            if self.interpolate:
                end = anchors.index_select(2, self.anchor_index + 1)
                loc = loc + self.segment_fraction * (end - start)
        else:
            loc, scale = cumulative_laplace(raw_loc, raw_scale)
        if self.refiner is None:
            pred = Prediction(loc=loc, scale=scale, pi=self.to_pi(m).squeeze(-1), pivots=pivots)
        else:
            loc_ref, scale_ref, m = self.refiner(loc, ctx, self.embedder)
            pi = self.to_pi(m).squeeze(-1)
            pred = Prediction(loc=loc_ref, scale=scale_ref, pi=pi, pivots=pivots, propose=(loc, scale))
        return pred.scattered(ctx.query, ctx.num_agents)
