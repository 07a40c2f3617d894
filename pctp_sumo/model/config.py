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
    - ``pivot_reembed = true``: between levels the detached pivots are embedded and fused into the
      query (q^(l) = E_pivot(P^(l−1))); false = the reference's plain carry-over of the query state.
    - ``pivot_per_step`` with ``pivot_grad = "metric"``: pivot heads output per-step displacements ×
      Δ_l (so they start at the trajectory heads' scale), but each output's gradient is passed back as
      if one unit were one metre, so a long interval does not multiply the pivot losses' gradient on
      the shared encoder by Δ_l (× 120 at 12 s). ``"gain"`` backpropagates through the ×Δ_l gain;
      ``pivot_per_step = false`` is the reference's per-pivot displacement in metres.

    **Loss balance** (``python benchmarks/bench_grad_balance.py --data D --horizon H --warmup 100
    --measure 6 [--set ...]``, D = 4,000 train / 500 val scenes of ``datasets/long12s.toml``,
    ``small``, seed 0): each term's gradient norm on the encoder after 100 training steps, the share of
    the last 50 steps on which ``grad_clip = 5`` was active, and the val (200 scenes) min-over-modes
    error at 1 s / minFDE₆.

    ======================================  ====  =============  ========  ===============
    pivot gradient, level weights           H     largest/least  clipped   val 1 s / FDE₆
    ======================================  ====  =============  ========  ===============
    gain (× Δ_l), paper × 1                 120   435× (pivot_1) 100 %     2.58 / 38.9 m
    metric, paper × 1                       120   14×  (traj)    0 %       1.11 / 32.9 m
    metric, reference × 1                   120   67×            4 %       0.90 / 31.0 m
    metric, paper × 3                       120   1.6×           0 %       0.98 / 29.0 m
    metric, reference × 3                   120   19×            18 %      0.83 / 29.6 m
    metric, paper × 1                       60    8.1×           46 %      1.08 / 11.8 m
    metric, paper × 3                       60    2.7×           46 %      1.25 / 12.0 m
    metric, reference × 3                   60    21× (pivot_3)  86 %      0.98 / 10.3 m
    metric, uniform × 2                     120   8.4× (pivot_3) 46 %      1.00 / 26.1 m
    metric, uniform × 2                     60    19×  (pivot_3) 88 %      0.99 / 10.6 m
    metric, uniform × 2, β = 4              30    30× (pivot_3)  100 %     0.87 / 3.39 m
    metric, uniform × 2, β = 4              60    3.2×           86 %      0.86 / 10.4 m
    metric, uniform × 2, β = 4              90    12× (cls)      58 %      0.92 / 19.3 m
    metric, uniform × 2, β = 4              120   4.6×           16 %      0.81 / 31.5 m
    same, seed 1, 20 measured batches       30    6.0×           100 %     0.87 / 3.31 m
    same, seed 1, 20 measured batches       90    8.2× (cls)     28 %      0.86 / 20.7 m
    seed 0, 2,000 scenes, 20 batches (*)    30    15.5× (cls)    100 %     0.83 / 3.32 m
    seed 0, 2,000 scenes, 20 batches (*)    90    16.9× (cls)    94 %      2.29 / 22.3 m
    seed 0, 2,000 scenes, 20 batches (*)    60    3.5× (pivot_1) 100 %     1.34 / 11.6 m
    seed 0, 2,000 scenes, 20 batches (*)    120   2.9× (pivot_1) 66 %      1.01 / 29.1 m
    seed 1, 2,000 scenes, 40 batches (*)    30    29×  (cls)     100 %     1.43 / 4.23 m
    seed 1, 2,000 scenes, 40 batches (*)    90    4.2× (cls)     90 %      1.82 / 22.9 m
    β = 16, seed 1, 40 batches (*)          30    7.2× (traj)    100 %     0.87 / 3.45 m
    β = 16, seed 0, 20 batches (*)          30    5.4× (traj)    100 %     1.04 / 3.27 m
    β = 16, seed 0, 20 batches (*)          60    32× (pivot_1)  100 %     1.11 / 10.1 m
    ======================================  ====  =============  ========  ===============

    All rows of the table above use the plain NLL (``nll_scale_power = 0``; see "β-NLL" below for
    the default since). Every row from "uniform × 2, β = 4" down, except the three β = 16 rows, is
    the then default (β here
    is PCTP's classification weight, ``pivot_beta``); the rows marked (*) ran on 17 Dec on another
    machine (an AVX2 CPU) with the horizon study's 2,000 train scenes (the first 3 and 9 s rows with
    ``--threads 2``, the others with ``--threads 1``): within 5× at 6 and 12 s (the coarsest level
    the smallest term, the classification term the largest at 6 s) and at 9 s on seed 1 (4.2×; seed
    0: 16.9×), not at 3 s on either seed (15.5×, 29×), where the classification term is the
    smallest. That term is starved there, not satisfied: its residual ‖softmax(π) − posterior‖₁ per
    agent (the benchmark prints it) is still 1.29 of 2 at 3 s, seed 1, while the finest level, whose
    pivots are 0.5 s apart with the sharpest Laplace scales, has the largest gradient and keeps the
    total norm at 25 (clipped to 5 on every step). β = 16 lifts the 3 s classification gradient 34×
    (5.4× and 7.2× largest/smallest, still not within 5×), but at 6 s makes it the largest term, 32×
    the smallest: one classification weight does not balance every horizon. Its val errors after
    100 steps are better at 6 s (seed 0) and move both ways at 3 s (better on seed 1, level in
    minFDE₆ and worse at 1 s on seed 0), but on the horizon study's budget
    (``eval/train/uniform2_beta16_6s.toml``, paired with the study's β = 4 cells by
    ``eval/compare_with_study.py``) it is no better: focal brier-minFDE₆ +2.5 % [−0.3, +5.3] at 6 s
    and +6.7 % [+2.0, +11.9] at 12 s (3 seeds each), the error at 1 s 1.40× and 1.45× β = 4's; the
    default stays 4. The
    × Δ_l gain let the endpoint term set the clip on every step; the metric gradient removes
    that, after which the trajectory term dominates unless the pivot terms are scaled up. With the
    paper's Δ_l/T_f the three levels' encoder gradients come out within 1.5× of each other (the finer
    levels' larger gradients are offset by their smaller weights); the reference's finest-heaviest
    order lets the finest level drive the encoder (17–21×). Weighting every level alike (``uniform``
    × 2: the finest level keeps about its default weight, the coarsest gets 5× its own) does not
    restore the balance either: the classification term, whose gradient reaches the encoder only
    through the mode logits, is then the smallest (8.4× and 19× below the finest level).
    Raising the small terms instead of lowering the finest (``uniform`` × 2 and the classification
    weight ``beta`` = 4) brings every term within 5× at 6 and 12 s, but not at 3 s (6–30×: the finest
    pivots, 0.5 s apart, have the sharpest Laplace scales and so the largest gradients) or 9 s
    (8–12×). The two 3 s / 9 s rows of different seeds and batch counts show how noisy one such
    measurement is: they differ by 5× at 3 s and 1.5× at 9 s.

    **Level weights: finest-heaviest (``reference`` × 3) against the paper's**, compared on the horizon
    study's budget (``pctp-sumo sweep eval/horizon_sweep.toml``: ``datasets/long12s.toml``, 2,000 train
    scenes, 1,000 steps at batch 4, the same 1,000 test scenes; seeds 0–2; min-over-modes error at
    1 s and brier-minFDE₆ at the horizon, focal agents):

    ===================  ====  ======================  =================  ====================
    level weights        H     1 s (m), seeds 0/1/2    ÷ QCNet-style 1 s  brier-minFDE₆ (m)
    ===================  ====  ======================  =================  ====================
    paper × 3            30    0.41 / 0.35 / 0.33      1.23×              2.92 / 2.78 / 2.73
    **reference × 3**    30    0.28 / 0.30 / 0.32      1.01×              2.48 / 2.60 / 2.66
    paper × 3            60    0.51 / 0.34 / 0.36      1.28×              7.69 / 6.82 / 6.93
    **reference × 3**    60    0.42 / 0.29 / 0.30      1.07×              7.30 / 6.68 / 6.94
    paper × 3            90    0.47 / 0.48 / 0.48      1.57×              12.72 / 13.19 / 13.50
    **reference × 3**    90    0.68 / 0.40 / 0.37      1.58×              13.10 / 13.11 / 12.86
    paper × 3            120   0.58 / 0.74 / 0.50      1.66×              21.41 / 21.97 / 19.35
    **reference × 3**    120   0.43 / 0.46 / 0.49      1.25×              19.96 / 18.84 / 19.26
    ===================  ====  ======================  =================  ====================

    (QCNet-style decoder, same seeds: 1 s 0.29 / 0.28 / 0.32, 0.30 / 0.31 / 0.33, 0.32 / 0.30 / 0.29, 0.34
    / 0.38 / 0.38 m; brier-minFDE₆ 2.86 / 2.40 / 2.55, 6.24 / 6.76 / 6.97, 11.94 / 11.92 / 11.69, 18.36 /
    18.89 / 18.75 m.) The finest pivots anchor every segment; training them hardest lowers brier-minFDE₆
    by 8.2, 2.4 and 7.5 % at 3, 6 and 12 s (12 s, seeds 0–1 paired: CI 5.5–16.0 %) and brings the first
    second within 1.01–1.25× of the QCNet-style decoder there, but not at 9 s, where it is level in brier
    (−0.9 %) and in the first second (1.58× against 1.57×). Three seeds: a direction, not a settled size.
    The price is the gradient balance above: the coarse level's encoder gradient is 17× below the finest
    level's at 12 s after 100 steps. The horizon study's main grid has run with these weights (and
    ``pivot_beta`` = 1) since 15 Dec, when they were the default (its 12 s seeds 0–1 were first trained as
    a ``finest_heaviest`` ablation, the other runs with ``eval/train/finest_heaviest_6s.toml`` with
    ``--horizon`` 30, 60, 90 or 120, the cells' settings, and were taken into the study's cache);
    ``paper`` × 3 is its ``paper_weights`` ablation.

    **The default since 17 Dec: balanced** (``uniform`` × 2, ``pivot_beta`` = 4, with the plain NLL;
    ``eval/train/uniform2_beta4_6s.toml`` with ``--horizon`` 30–120, seeds 0–2, the study's budget and
    test scenes, paired by ``python eval/compare_with_study.py --runs 'RUNS/run{h}_s{s}'``) is no less
    accurate than finest-heaviest at any horizon. Focal brier-minFDE₆ against those cells, paired, 95 %
    CI: −1.7 % [−7.1, +3.0] at 3 s, −3.5 % [−7.0, −0.0] at 6 s, −2.8 % [−8.5, +5.3] at 9 s, −0.8 % [−3.5,
    +2.0] at 12 s. Its 1 s error over QCNet-style's is 0.95×, 1.03×, **1.32×** and **1.33×**
    (finest-heaviest: 1.01×, 1.07×, 1.58×, 1.25×), the mode spread at 1 s 0.55–1.89 m. So lowering the
    finest level's weight is what cost the paper weights their accuracy, not balance itself. It meets 5×
    only at 6 and 12 s. The classification weight is PCTP's own (``pivot_beta``; ``beta`` weights the
    other decoders'), because 4 hurts the QCNet-style decoder: with ``beta`` = 4
    (``eval/train/qcnet_beta4_6s.toml``, same seeds and budget) it is +16.8 % [+12.0, +22.6] worse in
    brier-minFDE₆ at 6 s and +2.6 % [−1.0, +6.1] at 12 s than with 1.

    **β-NLL** (``nll_scale_power`` p: each coordinate's Laplace NLL × its detached scale^p; Seitzer
    et al., ICLR 2022). The plain NLL's location gradient is 1/b, so its terms weigh where the model is
    already sharp: the first steps, the finest pivots, short horizons. With p = 1 every regression
    term has an L1 gradient in metres. Gradient balance, as the (*) rows, seed 0 (p = 1: ``python
    benchmarks/bench_grad_balance.py --data data/long12s --horizon H --warmup 100 --measure 20 --val
    200 --threads 2 --seed 0``; ``--set nll_scale_power=0`` for the plain NLL):

    ====  =====================  =====================  ========  ==========================
    H     plain NLL (*)          p = 1: largest/least   clipped   val 1 s / FDE₆, plain → p = 1
    ====  =====================  =====================  ========  ==========================
    30    15.5× (cls least)      9.5× (cls / traj)      100 %     0.83 / 3.32 → 0.54 / 2.35 m
    60    3.5× (pivot_1 least)   16× (pivot_3 / cls)    100 %     1.34 / 11.6 → 0.77 / 7.38 m
    120   2.9× (pivot_1 least)   24× (traj / cls)       100 %     1.01 / 29.1 → 0.94 / 25.0 m
    ====  =====================  =====================  ========  ==========================

    So it does not balance the terms either (at 6 and 12 s the classification term, whose gradient reaches the
    encoder only through the mode logits, is now the least, its residual 1.1–1.3 of 2), but every val error
    after 100 steps is lower. Why the classification term is small: the K logits' gradients (softmax −
    posterior) sum to zero per agent, so what the logits share in how they depend on the encoder cancels. The
    benchmark's coherence ‖Σ_k G_k‖ / Σ_k ‖G_k‖ (G_k: the encoder gradient through logit k alone) is 0.33,
    0.12 and 0.07 at 3, 6 and 12 s (p = 1, seed 0, ``--threads 1``, where the same runs give 13×, 20× and 32×
    largest/least); what reaches the encoder through each logit, Σ_k ‖G_k‖, is 0.46, 0.28 and 0.18, within
    2.3× of the largest term. A weight large enough to lift the sum to within 5× would multiply that per-logit
    push by 2.6–6× at 6–12 s and overweight it at 3 s (the earlier ``pivot_beta = 16`` finding). The other
    small term is ``traj`` at 3 and 6 s (0.05, 0.09 against 0.63–0.68 for the finest pivots, 7–13×), whose
    segments are offsets from detached pivots (a likely reason, not measured). **The default since 17 Dec
    (late): p = 1, for every decoder**, from the horizon study's budget (``eval/train/betanll_6s.toml`` and
    ``eval/train/qcnet_betanll_6s.toml`` with ``--horizon`` 30, 60 and 120, seeds 0–2, the study's 1,000 test
    scenes; paired with the study's plain-NLL cells, and with each other, by ``python
    eval/compare_with_study.py --runs 'RUNS/run{h}_s{s}' --vs qcnet_bnll='QRUNS/run{h}_s{s}'``; focal
    brier-minFDE₆, 95 % CI over scenes and seeds):

    ================================  ====================  =====================  ====================
    paired (A against B)              3 s                   6 s                    12 s
    ================================  ====================  =====================  ====================
    PCTP p = 1 / PCTP p = 0           −7.0 [−9.9, −4.3]     −26.7 [−33.7, −19.4]   −31.9 [−35.9, −27.8]
    QCNet-style p = 1 / p = 0         −12.7 [−19.1, −4.9]   −3.1 [−6.4, +0.0]      −24.1 [−28.6, −19.3]
    PCTP p = 1 / QCNet-style p = 0    −12.2 [−18.9, −1.8]   −21.5 [−30.8, −13.2]   −30.7 [−35.2, −25.8]
    PCTP p = 1 / QCNet-style p = 1    +0.5 [−2.7, +3.6]     −19.0 [−28.3, −8.7]    −8.7 [−13.5, −3.8]
    ================================  ====================  =====================  ====================

    (%, A − B over B.) The price is the first second: the min-over-modes error at 1 s rises 1.04×,
    1.22× and 1.17× (3, 6, 12 s) for PCTP and 1.11×, 1.26× and 1.68× for QCNet-style. With both on
    p = 1, PCTP's first second is 0.90×, 1.03× and 0.87× QCNet-style's and its mode spread at 1 s
    1.16–1.40 m (6 and 12 s). The val curves' change over the last 20 % of training: −6.1, −1.7 and
    −3.2 % at 6 s, −2.1, +1.2 and +2.3 % at 12 s (PCTP, seeds 0–2).
    p = 0.5 (``eval/train/betanll05_6s.toml``, PCTP, 6 s, seeds 0–1 only) keeps part of the first
    second (0.88× p = 1's error at 1 s) but loses most of the gain: +23.0 % [+8.0, +45.4] in
    brier-minFDE₆ against p = 1, −7.6 % [−11.9, −3.5] against p = 0. The horizon study has been
    rerun with p = 1 (18 Dec; these 18 runs are its 3, 6 and 12 s main-grid cells): at 9 s too PCTP
    is ahead of QCNet-style, −5.9 % [−10.5, −0.9] (``eval/reports/horizon_sweep``).

    **Balancing by construction, and clipping that rarely acts, both cost accuracy** (18 Dec). Two
    training options aim at the issue's targets directly: ``[train] loss_balance = "grad_norm"``
    re-measures every term's encoder gradient every ``balance_every`` steps and moves each term's
    multiplier halfway (in log space) toward the value that equalises them
    (``pctp_sumo.training.balance``), and ``[train] grad_clip_quantile = 0.9`` clips at the 0.9
    quantile of the run's own gradient norms instead of at 5, so that it cuts spikes only. After 100
    steps at 12 s (``bench_grad_balance.py ... --horizon 120 --balance --balance-every 25
    --clip-quantile 0.9 --threads 2``, seed 0) the terms are within 5.04× (fixed weights: 24–32×),
    clipping was active on 2 % of the steps (fixed: 100 %), val 1 s / FDE₆ after 100 steps 0.97 /
    23.5 m (fixed: 0.94 / 25.0 m). At 3 s: 4.61×, 0.77 / 3.06 m (fixed: 0.54 / 2.35 m); at 6 s the
    classification term overshoots (multiplier 5.1, its norm 7.7× the least), 0.71 / 7.59 m (fixed:
    0.77 / 7.38 m): re-measured every 25 steps, the multipliers lag a balance that keeps moving.
    On the study's budget at 12 and 6 s (``eval/train/balanced_6s.toml``, ``balance_only_6s.toml``,
    ``clipq_only_6s.toml`` with ``--horizon 120`` or 60, paired with the study's p = 1 PCTP cells,
    which have fixed weights and clip 5, by ``compare_with_study.py``; focal brier-minFDE₆):

    ============================  =======================  =======================
    against the study's PCTP      12 s                     6 s (seeds 0, 1)
    ============================  =======================  =======================
    balanced, quantile clip       +13.6 % [+5.9, +23.0]    not run
    balanced, clip at 5           +12.6 % [+3.3, +22.4]    +15.6 % [+9.2, +20.6]
    fixed weights, quantile clip  +11.9 % [+4.6, +21.0]    +11.5 % [+6.7, +18.6]
    ============================  =======================  =======================

    (12 s: seeds 0–2 for the first row, 0–1 for the others.)

    Each change alone is worse than the defaults, so both stay off: equal encoder gradients are not
    what trains this model best, and the fixed clip, active on every step, acts as a per-step
    normalisation of the gradient (Adam then sees gradients of one norm) that the runs benefit from.
    The multipliers depend on the batch size: at the study's batch of 4 the classification
    multiplier ended at 0.38–0.98 in the five balanced 12 s runs, where at batch 16 it had risen to
    4.8 after 100 steps. The benchmark also prints each term's signal ‖E g‖ over its measured
    batches (unbiased, from the inner products of different batches' gradients), since one batch's
    norm mixes the mean push with the batch's noise: at 12 s,
    batch 16, fixed weights, after 100 steps, the trajectory term's batch norm is 0.35 but its signal
    0.0075 (the classification term: 0.013 and 0.011); at batch 4 (``--batch 4 --measure 40``) the
    trajectory term's signal is 0.42 of 0.55. So which term is "smallest" depends on the measure and
    the batch size; by signal the terms are 39× (batch 16) and 8.4× (batch 4) apart.

    Along a study cell's own 1,000 steps (``bench_grad_balance.py --config eval/train/betanll_6s.toml
    --at 100 250 500 1000 --measure 20``, seed 0, 18 Dec; the table is in the README) the largest /
    smallest term is 16.8, 6.2, 11.0, 16.3× at 3 s, 39.8, 6.9, 4.5, 6.5× at 6 s, 13.5, 2.4, 4.3, 3.4×
    at 9 s and 3.5, 6.4, 2.9, 3.6× at 12 s (seed 1: 18.1, 20.5, 10.7, 17.9× at 3 s and 19.0, 3.9, 5.4,
    6.4× at 6 s), with clipping active on every step: the classification
    term starts as the least and ends as the largest at 3–9 s, the trajectory term then the least.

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
      the second (``"pivot"``: it stays on its start pivot). It is not the default: after 120 steps
      (``eval/reports/pctp_ab``) it cuts the error at 1 s by 24–32 % but is 5.0 % [0.6, 9.2] worse in
      brier-minFDE₆ at 12 s; after the horizon study's 1,000 steps at batch 4 (12 s, seed 0, 1,000
      test scenes, one seed; ``eval/reports/pctp_ab/study_budget_12s``) it is worse everywhere: +17.3 %
      [13.8, 21.0] in brier-minFDE₆ and +58.9 % at 1 s.
      Interpolating the first segment only
      was tried and is not offered: one trajectory head then has to emit near-zero residuals for
      segment 0 and whole-segment displacements for the others, and at the A/B budget its error at
      1 s came out 70 % worse than ``"pivot"`` at 6 s.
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
    # loss
    pivot_loss_weights: Literal["paper", "reference", "uniform"] = "uniform"  # Δ_l/T_f, 0.75·P_l/P_max, 1
    pivot_loss_scale: float = 2.0  # multiplies every level's weight (see "Loss balance" above)
    pivot_beta: float = 4.0  # weight of PCTP's mode-classification loss (see "Loss balance" above)
    beta: float = 1.0  # weight of the other decoders' mode-classification (mixture NLL) loss
    nll_scale_power: float = 1.0  # regression NLLs × detached scale^p (β-NLL; 0 = plain NLL, see above)
    # constant velocity: K identical copies, or K speed factors spread over [0.5, 1.5]
    cv_modes: Literal["copies", "speed_scaled"] = "copies"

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
