"""Training: ``train`` (the loop behind ``pctp-sumo train``), ``load_run`` and ``predict`` (for the
evaluator), ``TrainConfig``/``RunConfig`` and the presets."""

from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig, TrainConfig, resolve_config
from pctp_sumo.training.loop import train
from pctp_sumo.training.predict import Predictions, load_run, predict

__all__ = [
    "TRAIN_PRESETS",
    "Predictions",
    "RunConfig",
    "TrainConfig",
    "load_run",
    "predict",
    "resolve_config",
    "train",
]
