"""PCTP decoder (paper §3.2–3.3; the reference code's ``modules/pctp_decoder.py``).

1. **Multi-scale pivot prediction.** Learnable mode queries pass through the pivot block once per
   level (weights tied across levels); a level-specific head emits that level's ``P_l`` pivots as
   cumulative displacements (and cumulative Laplace scales); with ``pivot_per_step`` each raw output
   is a displacement per future step, multiplied by the level's interval Δ_l, so pivot heads start at
   the output scale of trajectory heads (the reference's raw per-pivot displacements must grow Δ_l
   times larger, which a short CPU run does not afford). Between levels the query state carries
   over (reference code); with ``pivot_reembed`` the level's detached pivots are also Fourier/GRU
   embedded and fused into the query by a residual MLP (the paper's q^(l) = E_pivot(P^(l−1))).
2. **Pivot embedding.** The finest pivots, detached, are embedded (Fourier + GRU) into the query that
   replaces the pivot-stage query.
3. **Pivot-guided trajectory.** The trajectory block runs once (``one_shot``) or ``num_propose_steps``
   times (``recurrent``, one chunk each); per-step offsets are summed within each segment and added to
   the detached pivot that governs the segment (the origin for the first; ``PivotLayout.anchors``).
4. **Refinement** (optional), as QCNet's; π from the last query.

Stop-gradients: the pivots enter stages 2–3 only detached, so the trajectory and classification
losses never reach the pivot heads or the pivot block.
"""

from __future__ import annotations

import torch
from torch import nn

from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.decoders.common import (
    ContextBuilder,
    ModeBlock,
    PointSequenceEmbedder,
    Refiner,
    cumulative_laplace,
)
from pctp_sumo.model.encoder import SceneEncoding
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
        self.horizon = layout.horizon
        self.num_chunks = cfg.num_propose_steps if cfg.trajectory_decoding == "recurrent" else 1
        self.chunk = layout.horizon // self.num_chunks
        self.context = ContextBuilder(cfg)
        self.mode_emb = nn.Embedding(cfg.num_modes, h)
        self.pivot_block = ModeBlock(cfg, cfg.num_pivot_layers)
        self.to_pivot_loc = nn.ModuleList(MLPLayer(h, h, p * 2) for p in layout.schedule)
        self.to_pivot_scale = nn.ModuleList(MLPLayer(h, h, p * 2) for p in layout.schedule)
        self.embedder = PointSequenceEmbedder(cfg)
        reembed = cfg.pivot_reembed and layout.num_levels > 1
        self.pivot_fuse = MLPLayer(2 * h, h, h) if reembed else None
        self.traj_block = ModeBlock(cfg)
        self.to_loc = MLPLayer(h, h, self.chunk * 2)
        self.to_scale = MLPLayer(h, h, self.chunk * 2)
        self.refiner = Refiner(cfg, layout.horizon) if cfg.refine else None
        self.to_pi = MLPLayer(h, h, 1)
        # future step → index into [origin, pivot_0, …, pivot_{P-1}] of its governing anchor
        self.register_buffer("anchor_index", torch.tensor(layout.anchors) + 1, persistent=False)

    def forward(self, b: Batch, enc: SceneEncoding) -> Prediction:
        ctx = self.context(b, enc)
        n, k = enc.x_a.shape[0], self.num_modes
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
                )
            )
        finest = pivots[-1][0].detach()  # stop-gradient: pivots → embedding and anchors
        m = self.embedder(finest)
        locs, scales = [], []
        kv = self.traj_block.keys_values(ctx)
        for _ in range(self.num_chunks):
            m = self.traj_block(m, ctx, kv)
            locs.append(self.to_loc(m).view(n, k, self.chunk, 2))
            scales.append(self.to_scale(m).view(n, k, self.chunk, 2))
        raw_loc, raw_scale = torch.cat(locs, dim=2), torch.cat(scales, dim=2)
        if self.use_ptp:
            loc, scale = cumulative_laplace(raw_loc, raw_scale, segment=self.layout.segment_length)
            anchors = torch.cat([finest.new_zeros(n, k, 1, 2), finest], dim=2)
            loc = loc + anchors.index_select(2, self.anchor_index)
        else:
            loc, scale = cumulative_laplace(raw_loc, raw_scale)
        if self.refiner is None:
            return Prediction(loc=loc, scale=scale, pi=self.to_pi(m).squeeze(-1), pivots=pivots)
        loc_ref, scale_ref, m = self.refiner(loc, ctx, self.embedder)
        return Prediction(
            loc=loc_ref, scale=scale_ref, pi=self.to_pi(m).squeeze(-1), pivots=pivots, propose=(loc, scale)
        )
