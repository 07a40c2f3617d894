"""Endpoint completion: a single goal pivot (the endpoint) is predicted first, then the trajectory
is completed from the origin conditioned on the embedded, detached goal — the PCTP decoder with the
schedule ``(1,)`` (one level, one segment governed by the origin)."""

from __future__ import annotations

from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.decoders.pctp import PctpDecoder
from pctp_sumo.model.pivots import pivot_layout


def endpoint_decoder(cfg: ModelConfig, horizon: int) -> PctpDecoder:
    return PctpDecoder(cfg, pivot_layout(horizon, (1,)))
