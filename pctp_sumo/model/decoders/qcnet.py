"""QCNet-style decoder: learnable mode queries, ``num_propose_steps`` recurrent passes of one block
(each emitting the next chunk of per-step displacements, summed over the whole horizon), then an
optional refinement stage; π from the last query."""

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
from pctp_sumo.model.prediction import Prediction


class QCNetDecoder(nn.Module):
    def __init__(self, cfg: ModelConfig, horizon: int) -> None:
        super().__init__()
        h = cfg.hidden_dim
        self.num_modes = cfg.num_modes
        self.num_steps = cfg.num_propose_steps
        self.chunk = horizon // cfg.num_propose_steps
        self.context = ContextBuilder(cfg)
        self.mode_emb = nn.Embedding(cfg.num_modes, h)
        self.propose_block = ModeBlock(cfg)
        self.to_loc = MLPLayer(h, h, self.chunk * 2)
        self.to_scale = MLPLayer(h, h, self.chunk * 2)
        self.embedder = PointSequenceEmbedder(cfg) if cfg.refine else None
        self.refiner = Refiner(cfg, horizon) if cfg.refine else None
        self.to_pi = MLPLayer(h, h, 1)

    def forward(self, b: Batch, enc: SceneEncoding) -> Prediction:
        ctx = self.context(b, enc)
        n = len(ctx.query)
        m = self.mode_emb.weight.unsqueeze(0).expand(n, -1, -1)
        locs, scales = [], []
        kv = self.propose_block.keys_values(ctx)
        for _ in range(self.num_steps):
            m = self.propose_block(m, ctx, kv)
            locs.append(self.to_loc(m).view(n, self.num_modes, self.chunk, 2))
            scales.append(self.to_scale(m).view(n, self.num_modes, self.chunk, 2))
        loc, scale = cumulative_laplace(torch.cat(locs, dim=2), torch.cat(scales, dim=2))
        if self.refiner is None:
            pred = Prediction(loc=loc, scale=scale, pi=self.to_pi(m).squeeze(-1))
        else:
            loc_ref, scale_ref, m = self.refiner(loc, ctx, self.embedder)
            pi = self.to_pi(m).squeeze(-1)
            pred = Prediction(loc=loc_ref, scale=scale_ref, pi=pi, propose=(loc, scale))
        return pred.scattered(ctx.query, ctx.num_agents)
