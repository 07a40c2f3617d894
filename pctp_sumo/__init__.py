"""pctp-sumo: SUMO traffic → Argoverse 2 motion-forecasting scenarios, PCTP training and evaluation."""

__version__ = "0.1.0"
