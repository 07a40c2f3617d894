"""``ModelConfig``: every setting of the encoder, the decoders and the loss, as one frozen dataclass.

Loaded from a TOML ``[model]`` table with ``pctp_sumo.config.load_dataclass(ModelConfig, d, source)``;
``__post_init__`` raises ``ValueError`` for impossible combinations, which ``load_dataclass`` turns into
a ``PctpError`` naming the file. Checks that need the horizon (each pivot count divides it) happen in
``build_model``.

Units: radii in metres; ``time_span``, ``num_t2m_steps`` and ``history_steps`` in raw 10 Hz steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Method = Literal["pctp", "qcnet", "endpoint", "mlp", "cv"]


@dataclass(frozen=True)
class ModelConfig:
    """Model settings (defaults = QCNet's AV2 settings with the paper's PCTP decoder).

    Methods (all except ``cv`` share the QCNet-style encoder):

    - ``pctp``: multi-scale pivot prediction, then pivot-guided trajectory decoding (paper §3).
    - ``qcnet``: QCNet's decoder: ``num_propose_steps`` recurrent propose passes, optional refinement.
    - ``endpoint``: endpoint completion: one goal pivot (the endpoint) predicted first, then the
      trajectory decoded from the origin conditioned on that goal (``pivot_schedule`` is ignored).
    - ``mlp``: one-shot MLP decoder on the agent's last encoding plus a mode embedding, no attention.
    - ``cv``: constant velocity from the last observed velocity; no parameters (see ``cv_modes``).

    PCTP follows the paper (§3.2–3.3) where the reference code departs from it, and keeps each
    reference behaviour as an option:

    - ``trajectory_query = "pivot"``: every finest-level pivot and the current position p_0 gets its
      own query (Fourier of its agent-frame position, of the displacement to the next pivot and of its
      time, plus the detached pivot-stage mode query), which attends to history, map and agents; segment
      i is decoded from p_i's query as offsets from p_i. ``"reference"``: one query per mode, the GRU
      embedding of the detached finest pivots (the reference code).
    - ``pivot_context = "pivot"`` (§3.3's pivot-to-context cross-attention): each per-pivot query
      attends to the polygons (with ``pivot_agents`` also the agents at the present) within
      ``pivot_radius`` of its own detached pivot, in the frame of that pivot and its segment's
      heading, instead of those around the agent (``"agent"``, the reference code). ``"auto"`` (the
      default): ``"pivot"`` for PCTP with per-pivot queries, ``"agent"`` for every other decoder; on
      long12s's dev split pivot context lowered PCTP's brier-minFDE₆ at 12 s by 2.9 % (both
      intervals exclude 0) and left 6 s unresolved (+1.5 %), at 500 steps, 3 seeds
      (eval/reports/pivot_context). See docs/model.md.
    - ``pivot_reembed = true``: between levels the detached pivots are embedded and fused into the
      query (q^(l) = E_pivot(P^(l−1))); false = the reference's plain carry-over of the query state.
    - ``pivot_per_step`` with ``pivot_grad = "metric"``: pivot heads output per-step displacements ×
      Δ_l (so they start at the trajectory heads' scale), but each output's gradient is passed back as
      if one unit were one metre, so a long interval does not multiply the pivot losses' gradient on
      the shared encoder by Δ_l (× 120 at 12 s). ``"gain"`` backpropagates through the ×Δ_l gain;
      ``pivot_per_step = false`` is the reference's per-pivot displacement in metres.

    The loss's defaults (level weights, ``pivot_beta``, the β-NLL) and the measurements behind them
    are in ``docs/model.md``.

    Two more defaults keep its cost near QCNet's: the pivot block has ``num_pivot_layers = 1``
    cross-attention layer per pass (reference: 2) and the trajectory is decoded ``one_shot`` (the
    reference's shipped config; its compiled config uses ``recurrent``).

    Table-4 ablation switches (``pctp`` only):

    - ``use_pp`` (pivot prediction): off removes the pivot stage altogether; the decoder is then
      QCNet's propose(+refine) decoder with mode selection on the trajectory (same as ``qcnet``).
      Turning it off requires ``use_msp`` and ``use_ptp`` off too.
    - ``use_msp`` (multi-scale pivots): off predicts only the finest level of ``pivot_schedule`` in
      one pass of the pivot block; on runs one weight-tied pass per level with level-specific heads.
    - ``use_ptp`` (pivot-guided trajectory): off decodes the trajectory as one cumulative sum from the
      origin over the whole horizon (still conditioned on the embedded pivots); on decodes each
      segment as offsets from the detached pivot that governs it (the origin for the first).
      ``segment_base = "interpolate"`` adds the straight line from that pivot to the next one to the
      offsets, so a segment with zero offsets runs along the line between its two pivots and ends on
      the second (``"pivot"``: it stays on its start pivot; why it is not the default: ``docs/model.md``).
    """

    method: Method = "pctp"
    # sizes
    hidden_dim: int = 128
    num_heads: int = 8
    num_modes: int = 6
    num_freq_bands: int = 64
    num_map_layers: int = 1
    num_agent_layers: int = 2
    num_dec_layers: int = 2
    num_pivot_layers: int = 1  # cross-attention layers in PCTP's pivot block (reference: num_dec_layers)
    dropout: float = 0.1
    # graphs: radii in metres, neighbours per destination capped at max_neighbors (nearest kept)
    pl2pl_radius: float = 150.0
    pl2a_radius: float = 50.0
    a2a_radius: float = 50.0
    pl2m_radius: float = 150.0
    a2m_radius: float = 150.0
    max_neighbors: int = 300
    # time, in raw steps
    time_span: int = 10  # encoder temporal attention reaches this many steps back
    num_t2m_steps: int = 30  # decoder queries attend to the last this many history steps
    history_steps: int = 0  # encode only the last this many observed steps (0 = all)
    history_stride: int = 1  # encode every history_stride-th step, counted back from the last
    # decoders
    num_propose_steps: int = 3  # recurrent chunks of QCNet's proposal and of PCTP's recurrent decoding
    pivot_schedule: tuple[int, ...] = (1, 2, 6)  # pivots per level, coarse → fine, at the horizon
    pivot_per_step: bool = True  # pivot heads output per-step displacements × Δ_l (reference: per pivot)
    pivot_grad: Literal["metric", "gain"] = "metric"  # backward of the × Δ_l gain (see above)
    pivot_reembed: bool = True  # paper: fuse embedded pivots into the query between levels
    trajectory_query: Literal["pivot", "reference"] = "pivot"  # per-pivot queries, or one per mode
    trajectory_decoding: Literal["one_shot", "recurrent"] = "one_shot"
    refine: bool = True  # QCNet-style refinement after the proposal / pivot-guided trajectory
    use_pp: bool = True
    use_msp: bool = True
    use_ptp: bool = True
    segment_base: Literal["pivot", "interpolate"] = "pivot"  # what a segment's offsets are added to
    # where the per-pivot trajectory queries look: around the agent now, or around their own pivot
    pivot_context: Literal["auto", "agent", "pivot"] = "auto"
    pivot_radius: float = 30.0  # m: polygons (and agents) within this of a query's pivot (pivot context)
    pivot_agents: bool = False  # pivot context: also the agents (at the present) around each pivot
    # loss
    pivot_loss_weights: Literal["paper", "reference", "uniform"] = "uniform"  # Δ_l/T_f, 0.75·P_l/P_max, 1
    pivot_loss_scale: float = 2.0  # multiplies every level's weight (see "Loss balance" above)
    pivot_beta: float = 4.0  # weight of PCTP's mode-classification loss (see "Loss balance" above)
    beta: float = 1.0  # weight of the other decoders' mode-classification (mixture NLL) loss
    nll_scale_power: float = 1.0  # regression NLLs × detached scale^p (β-NLL; 0 = plain NLL, see above)
    # constant velocity: K identical copies, or K speed factors spread over [0.5, 1.5]
    cv_modes: Literal["copies", "speed_scaled"] = "copies"

    @property
    def pivot_local(self) -> bool:
        """Whether the per-pivot queries read the context around their own pivots: ``pivot_context``
        resolved (``"auto"``: for PCTP with per-pivot queries)."""
        if self.pivot_context == "auto":
            return self.method == "pctp" and self.use_pp and self.trajectory_query == "pivot"
        return self.pivot_context == "pivot"

    def __post_init__(self) -> None:
        positive = (
            "hidden_dim",
            "num_heads",
            "num_modes",
            "num_freq_bands",
            "num_dec_layers",
            "num_pivot_layers",
            "max_neighbors",
            "time_span",
            "num_t2m_steps",
            "history_stride",
            "num_propose_steps",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"model.{name} must be at least 1, got {getattr(self, name)}")
        for name in ("num_map_layers", "num_agent_layers", "history_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"model.{name} must not be negative, got {getattr(self, name)}")
        if self.hidden_dim % self.num_heads:
            raise ValueError(
                f"model.hidden_dim = {self.hidden_dim} is not divisible by num_heads = {self.num_heads}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"model.dropout must be in [0, 1), got {self.dropout}")
        for name in ("beta", "pivot_beta"):
            if getattr(self, name) < 0:
                raise ValueError(f"model.{name} must not be negative, got {getattr(self, name)}")
        if not 0.0 <= self.nll_scale_power <= 1.0:
            raise ValueError(
                f"model.nll_scale_power must be in [0, 1] (0 = plain NLL, 1 = L1 location gradients), "
                f"got {self.nll_scale_power}"
            )
        if not self.pivot_loss_scale > 0:
            raise ValueError(
                f"model.pivot_loss_scale must be positive, got {self.pivot_loss_scale} "
                "(without pivot losses the pivot heads never learn)"
            )
        for name in ("pl2pl_radius", "pl2a_radius", "a2a_radius", "pl2m_radius", "a2m_radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"model.{name} must be positive, got {getattr(self, name)}")
        if not self.pivot_radius > 0:
            raise ValueError(f"model.pivot_radius must be positive (metres), got {self.pivot_radius}")
        if self.pivot_context == "pivot":
            pivotless = self.method not in ("pctp", "endpoint") or not self.use_pp
            if pivotless or self.trajectory_query != "pivot":
                raise ValueError(
                    "model.pivot_context = 'pivot' needs a decoder with per-pivot trajectory queries "
                    f"(method pctp or endpoint, use_pp, trajectory_query = 'pivot'); got method = "
                    f"{self.method!r}, use_pp = {self.use_pp}, trajectory_query = {self.trajectory_query!r}"
                )
        s = self.pivot_schedule
        if not s or any(p < 1 for p in s) or any(b < a for a, b in zip(s, s[1:])):
            raise ValueError(
                f"model.pivot_schedule = {list(s)} must be a non-empty list of positive pivot counts, "
                "coarse to fine (non-decreasing)"
            )
        if not self.use_pp and (self.use_msp or self.use_ptp):
            raise ValueError(
                "model.use_pp = false needs use_msp = false and use_ptp = false "
                "(multi-scale pivots and pivot-guided decoding both need pivot prediction)"
            )

    @property
    def head_dim(self) -> int:
        return self.hidden_dim // self.num_heads
