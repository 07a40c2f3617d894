"""Training: ``train`` (the loop behind ``pctp-sumo train``), ``load_run`` and ``predict`` (for the
evaluator), ``TrainConfig``/``RunConfig`` and the presets. Importing it checks the torch version
(``pctp_sumo.torch_floor``)."""

from pctp_sumo.torch_floor import check_torch
from pctp_sumo.training.config import TRAIN_PRESETS, RunConfig, TrainConfig, resolve_config
from pctp_sumo.training.loop import train
from pctp_sumo.training.predict import Predictions, load_run, predict

check_torch()  # one line naming both versions, before an older torch fails deep in a step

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
