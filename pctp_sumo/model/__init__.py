"""PCTP and its baselines in plain PyTorch: QCNet-style encoder, PCTP / QCNet / endpoint / MLP
decoders, constant velocity, and the losses.

    from pctp_sumo.model import ModelConfig, PRESETS, build_model, Prediction
    model = build_model(PRESETS["small"], num_history=50, horizon=60)
    pred = model(batch); total, parts = model.loss(batch, pred)
"""

from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.pivots import PivotLayout, pivot_layout, scale_schedule
from pctp_sumo.model.prediction import Prediction
from pctp_sumo.model.predictor import Predictor, build_model
from pctp_sumo.model.presets import PRESETS

__all__ = [
    "ModelConfig",
    "PRESETS",
    "PivotLayout",
    "Prediction",
    "Predictor",
    "build_model",
    "pivot_layout",
    "scale_schedule",
]
