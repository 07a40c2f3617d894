"""Named model sizes: ``tiny`` (tests), ``small`` (trains usefully on 2 CPU cores), ``paper``
(QCNet's AV2 size: H = 128, 8 heads, K = 6; the ``qcnet`` method counts ≈ 7.66 M parameters).

Pick a method with ``dataclasses.replace(PRESETS["small"], method="qcnet")``.
"""

from __future__ import annotations

from pctp_sumo.model.config import ModelConfig

PRESETS: dict[str, ModelConfig] = {
    "tiny": ModelConfig(
        hidden_dim=16,
        num_heads=2,
        num_freq_bands=4,
        num_map_layers=1,
        num_agent_layers=1,
        num_dec_layers=1,
        dropout=0.0,
        max_neighbors=16,
        history_steps=10,
        history_stride=2,
        num_t2m_steps=10,
        time_span=4,
    ),
    # Where the CPU time goes at AV2 scale: the agent encoder's N×T tokens (temporal, per-step map and
    # agent attention). ``small`` encodes the last 2 s at 5 Hz (10 tokens per agent) with narrow
    # features and caps neighbours, so a step costs a few ms per scene. No dropout and 8 neighbours
    # per destination: each made a step ~10 % faster on 2 cores with val brier-minFDE6 within the
    # seed spread (benchmarks/accuracy).
    "small": ModelConfig(
        hidden_dim=64,
        num_heads=4,
        num_freq_bands=16,
        num_map_layers=1,
        num_agent_layers=1,
        num_dec_layers=1,
        dropout=0.0,
        max_neighbors=8,
        pl2a_radius=30.0,
        a2a_radius=30.0,
        pl2m_radius=60.0,
        a2m_radius=60.0,
        pl2pl_radius=25.0,
        refine=False,
        history_steps=20,
        history_stride=2,
        time_span=6,
        num_t2m_steps=20,
    ),
    "paper": ModelConfig(),
}
