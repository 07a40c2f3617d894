"""``build_model``: config + history length + horizon → a ``Predictor`` (encoder + decoder + loss)."""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn

from pctp_sumo.data.batch import Batch
from pctp_sumo.errors import PctpError
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.cv import ConstantVelocity
from pctp_sumo.model.decoders.endpoint import endpoint_decoder
from pctp_sumo.model.decoders.mlp import MLPDecoder
from pctp_sumo.model.decoders.pctp import PctpDecoder
from pctp_sumo.model.decoders.qcnet import QCNetDecoder
from pctp_sumo.model.encoder import SceneEncoder
from pctp_sumo.model.layers.mlp import init_weights
from pctp_sumo.model.losses import compute_loss, loss_terms
from pctp_sumo.model.pivots import PivotLayout, pivot_layout
from pctp_sumo.model.prediction import Prediction


class Predictor(nn.Module):
    """A trajectory predictor for a fixed history length and horizon (both in 10 Hz steps)."""

    def __init__(self, cfg: ModelConfig, num_history: int, horizon: int) -> None:
        super().__init__()
        self.cfg, self.num_history, self.horizon = cfg, num_history, horizon
        self.layout: PivotLayout | None = None
        self.encoder: SceneEncoder | None = None
        method = cfg.method
        if method == "pctp" and not cfg.use_pp:
            method = "qcnet"  # without pivot prediction PCTP is the QCNet-style decoder
        if method == "cv":
            self.decoder: nn.Module = ConstantVelocity(cfg, horizon)
            return
        self.encoder = SceneEncoder(cfg)
        if method == "pctp":
            levels = cfg.pivot_schedule if cfg.use_msp else cfg.pivot_schedule[-1:]
            pivot_layout(horizon, cfg.pivot_schedule)  # the error names the whole schedule
            self.layout = pivot_layout(horizon, levels)
            self.decoder = PctpDecoder(cfg, self.layout)
        elif method == "endpoint":
            self.decoder = endpoint_decoder(cfg, horizon)
            self.layout = self.decoder.layout
        elif method == "qcnet":
            self.decoder = QCNetDecoder(cfg, horizon)
        elif method == "mlp":
            self.decoder = MLPDecoder(cfg, horizon)
        self.apply(init_weights)

    @property
    def trainable(self) -> bool:
        return self.encoder is not None

    def forward(self, batch: Batch) -> Prediction:
        if batch.num_history != self.num_history:
            raise PctpError(
                f"batch has {batch.num_history} history steps but the model was built for {self.num_history}"
            )
        if self.encoder is None:
            return self.decoder(batch)
        return self.decoder(batch, self.encoder(batch))

    def loss(
        self, batch: Batch, pred: Prediction, multipliers: Mapping[str, float] | None = None
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        self._check_horizon(batch)
        return compute_loss(self.cfg, self.layout, batch, pred, multipliers)

    def loss_terms(self, batch: Batch, pred: Prediction) -> dict[str, torch.Tensor]:
        """The named loss terms at their fixed weights (what ``loss`` sums)."""
        self._check_horizon(batch)
        return loss_terms(self.cfg, self.layout, batch, pred)

    def _check_horizon(self, batch: Batch) -> None:
        if batch.horizon != self.horizon:
            raise PctpError(f"batch horizon {batch.horizon} differs from the model's horizon {self.horizon}")


def build_model(cfg: ModelConfig, num_history: int, horizon: int) -> Predictor:
    """Validate the config against the data shape (PctpError naming the setting) and build the model."""
    if num_history < 2:
        raise PctpError(f"num_history must be at least 2 steps, got {num_history}")
    recurrent = cfg.method == "qcnet" or (cfg.method == "pctp" and not cfg.use_pp)
    recurrent |= cfg.method in ("pctp", "endpoint") and cfg.trajectory_decoding == "recurrent"
    if cfg.method != "cv" and recurrent and horizon % cfg.num_propose_steps:
        raise PctpError(
            f"num_propose_steps = {cfg.num_propose_steps} does not divide the horizon of {horizon} steps"
        )
    if cfg.method in ("pctp", "endpoint") and cfg.use_pp and cfg.trajectory_query == "pivot":
        finest = 1 if cfg.method == "endpoint" else cfg.pivot_schedule[-1]
        if cfg.trajectory_decoding == "recurrent" and finest % cfg.num_propose_steps:
            raise PctpError(
                f"trajectory_query = 'pivot' with recurrent decoding: num_propose_steps = "
                f"{cfg.num_propose_steps} does not divide the {finest} segment(s) of the finest level "
                "(each pass decodes whole segments); use one_shot or trajectory_query = 'reference'"
            )
    return Predictor(cfg, num_history, horizon)
