"""Constant-velocity baseline (no parameters, nothing to train).

Each agent keeps its last observed velocity (rotated into its own frame at the last observed step):
``loc[t] = c_k · v · (t+1)·Δt`` with Δt = 0.1 s. ``cv_modes = "copies"`` gives K identical modes
(c_k = 1, so minFDE_K = minFDE_1); ``"speed_scaled"`` spreads c_k evenly over [0.5, 1.5]. π is
uniform. Scales grow linearly, ``0.1 + 0.5·τ`` m at τ seconds ahead, a fixed heuristic used only by
NLL-type numbers.
"""

from __future__ import annotations

import torch
from torch import nn

from pctp_sumo.constants import STEP_HZ
from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.prediction import Prediction


class ConstantVelocity(nn.Module):
    def __init__(self, cfg: ModelConfig, horizon: int) -> None:
        super().__init__()
        k = cfg.num_modes
        factors = torch.ones(k) if cfg.cv_modes == "copies" or k == 1 else torch.linspace(0.5, 1.5, k)
        self.register_buffer("factors", factors, persistent=False)
        tau = torch.arange(1, horizon + 1, dtype=torch.float32) / STEP_HZ
        self.register_buffer("tau", tau, persistent=False)

    def forward(self, b: Batch) -> Prediction:
        v = b.agent_velocity[:, -1]
        c, s = b.theta.cos(), b.theta.sin()
        v_agent = torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], dim=-1)
        loc = self.factors.view(1, -1, 1, 1) * self.tau.view(1, 1, -1, 1) * v_agent.view(-1, 1, 1, 2)
        scale = (0.1 + 0.5 * self.tau).view(1, 1, -1, 1).expand_as(loc)
        pi = loc.new_zeros(loc.shape[:2])
        return Prediction(loc=loc, scale=scale.contiguous(), pi=pi)
