"""One-shot MLP decoder: each mode query is the agent's last encoder token plus a learnable mode
embedding; MLP heads emit the whole trajectory (cumulative displacements and scales) and π at once."""

from __future__ import annotations

from torch import nn

from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.decoders.common import cumulative_laplace
from pctp_sumo.model.encoder import SceneEncoding
from pctp_sumo.model.layers.mlp import MLPLayer
from pctp_sumo.model.prediction import Prediction


class MLPDecoder(nn.Module):
    def __init__(self, cfg: ModelConfig, horizon: int) -> None:
        super().__init__()
        h = cfg.hidden_dim
        self.horizon = horizon
        self.mode_emb = nn.Embedding(cfg.num_modes, h)
        self.body = MLPLayer(h, h, h)
        self.to_loc = MLPLayer(h, h, horizon * 2)
        self.to_scale = MLPLayer(h, h, horizon * 2)
        self.to_pi = MLPLayer(h, h, 1)

    def forward(self, b: Batch, enc: SceneEncoding) -> Prediction:
        x = enc.x_a[:, -1]
        n = x.shape[0]
        m = self.body(x.unsqueeze(1) + self.mode_emb.weight.unsqueeze(0))
        k = m.shape[1]
        loc, scale = cumulative_laplace(
            self.to_loc(m).view(n, k, self.horizon, 2), self.to_scale(m).view(n, k, self.horizon, 2)
        )
        return Prediction(loc=loc, scale=scale, pi=self.to_pi(m).squeeze(-1))
