"""The one scoring function behind ``pctp-sumo eval`` and every sweep cell: predictions in, the long
breakdown table out (overall, by focal behaviour where known, by object type, at every horizon cut).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd

from pctp_sumo.metrics.av2 import DEFAULT_KS
from pctp_sumo.metrics.breakdown import breakdown_table
from pctp_sumo.scenarios.types import OBJECT_TYPES


class PredictionsLike(Protocol):
    """What ``pctp_sumo.training.predict`` returns (one row per focal or scored agent)."""

    scenario_ids: Sequence[str]
    track_ids: Sequence[str]
    object_types: Sequence[Any]
    loc: Any  # (S, K, F, 2) agent frame
    prob: Any  # (S, K)
    target: Any  # (S, F, 2) agent frame
    target_valid: Any  # (S, F)
    origin: Any  # (S, 2) map frame
    theta: Any  # (S,)


def as_numpy(x: Any, dtype: type = np.float64) -> np.ndarray:
    """numpy or torch (any device) in, a numpy array of ``dtype`` out."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def object_type_names(values: Sequence[Any]) -> list[str]:
    """Object types as AV2 strings, from strings, ``ObjectType`` members or ``OBJECT_TYPES`` indices."""
    out = []
    for v in values:
        if isinstance(v, int | np.integer):
            out.append(OBJECT_TYPES[int(v)].value)
        else:
            out.append(str(getattr(v, "value", v)))
    return out


def score_predictions(
    preds: PredictionsLike, behaviours: Sequence[str] | None = None, ks: Sequence[int] = DEFAULT_KS
) -> pd.DataFrame:
    """The breakdown table of ``preds``: overall, by behaviour (if ``behaviours``, one label per row)
    and by object type, at every horizon cut."""
    groups: dict[str, list[str]] = {"object_type": object_type_names(preds.object_types)}
    if behaviours is not None:
        groups = {"behaviour": list(behaviours), **groups}
    return breakdown_table(
        as_numpy(preds.loc),
        as_numpy(preds.prob),
        as_numpy(preds.target),
        as_numpy(preds.target_valid, bool),
        groups,
        ks,
    )
