"""AV2 motion-forecasting metrics (``av2``), their breakdown by horizon cut and group (``breakdown``),
the scoring of a set of predictions (``scoring``) and a metrics.json's scores as a type (``record``).

Numpy and pandas only: the trainer scores its val split every epoch with these, and the evaluation
stage builds its files and reports on top of them.
"""

from pctp_sumo.metrics.av2 import DEFAULT_KS, MISS_THRESHOLD_M, compute_metrics, metrics_by_horizon
from pctp_sumo.metrics.breakdown import breakdown_table, metric_columns, terminal_summary
from pctp_sumo.metrics.record import MetricsRecord
from pctp_sumo.metrics.scoring import object_type_names, score_predictions

__all__ = [
    "DEFAULT_KS",
    "MISS_THRESHOLD_M",
    "MetricsRecord",
    "breakdown_table",
    "compute_metrics",
    "metric_columns",
    "metrics_by_horizon",
    "object_type_names",
    "score_predictions",
    "terminal_summary",
]
