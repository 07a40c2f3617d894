"""Loss balance: each loss term's gradient norm on the shared encoder, after a warm-up of real training.

    python benchmarks/bench_grad_balance.py --data DIR [--preset small | --config RUN.toml]
        [--horizon-steps 60]
        [--warmup 150 | --at 100 500 1000] [--measure 8] [--set trajectory_query=reference ...] [--seed 0]

Trains ``--warmup`` optimizer steps exactly as ``pctp-sumo train`` does (AdamW, the config's lr and
batch, linear warm-up then cosine over the warm-up steps, gradient clipping), counting the steps on
which clipping was active (total gradient norm above ``grad_clip``, or above the ``--clip-quantile``
of the norms so far). Then, on ``--measure`` further train batches, each term of ``model.loss`` is
backpropagated alone and the L2 norm of its gradient over the encoder's parameters is recorded.
Prints the mean norm per term, the largest/smallest ratio (aim: at most 5x), the classification
residual (how far the mode probabilities are from their target), its coherence (how much of what
reaches the encoder through the K logits cancels in their sum) and, on the first ``--val`` val
scenes, the min-over-modes error at 1 s and minFDE_6 at the horizon, so that settings (e.g. level
weights) can be compared on the same runs. ``--set`` overrides ``ModelConfig`` fields
(``key=value``, values parsed as TOML, e.g. ``--set 'pivot_schedule=[1,3,6]'``).

``--at S1 S2 …`` measures along one run instead, whose schedule spans the largest count (with
``--config eval/train/betanll_6s.toml --at 100 250 500 1000``: a horizon-study cell's training), and
ends with one line per point. The measured batches are drawn from the training order, so the run
after the first point sees its batches later than ``pctp-sumo train`` would.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import tomllib
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from pctp_sumo.config import load_dataclass, to_dict
from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import open_split
from pctp_sumo.model import ModelConfig, build_model
from pctp_sumo.model.losses import mixture_nll
from pctp_sumo.training.balance import LossBalance, encoder_grad_norms, encoder_grads, encoder_params
from pctp_sumo.training.config import resolve_config
from pctp_sumo.training.optim import clip_gradients, cosine_lambda, param_groups


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        out[key.strip()] = tomllib.loads(f"v = {value}")["v"]
    return out


def classification_logit_grad(pred, batch: Batch) -> torch.Tensor:
    """(N, K) gradient of the mixture NLL on the logits: per valid agent (softmax(π) − posterior)
    over the number of valid agents, 0 for the others. The classification term's own logit gradient
    is this times its weight."""
    logits = pred.pi.detach().requires_grad_()
    nll = mixture_nll(
        pred.loc[:, :, -1].detach(),
        pred.scale[:, :, -1].detach(),
        logits,
        batch.target[:, -1],
        batch.target_valid[:, -1],
    )
    (grad,) = torch.autograd.grad(nll, logits)
    return grad


def classification_residual(logit_grad: torch.Tensor) -> float:
    """Mean over agents of ‖softmax(π) − posterior‖₁, from ``classification_logit_grad`` (0: the mode
    probabilities already match the detached endpoints' posterior; at most 2).

    A small classification gradient on the encoder with a small residual means the term is nearly
    satisfied; with a large one, that little of it reaches the encoder."""
    return float(logit_grad.abs().sum())


def _norm(grads) -> float:
    """L2 norm over a sequence of gradient tensors (``None`` = no gradient)."""
    return float(torch.nn.utils.get_total_norm([g for g in grads if g is not None]))


def logit_coherence(logits: torch.Tensor, logit_grad: torch.Tensor, params: list[torch.Tensor]) -> float:
    """‖Σ_k G_k‖ / Σ_k ‖G_k‖ for (N, K) ``logits`` and the loss's gradient on them, where G_k is the
    gradient on ``params`` that reaches them through logit k alone.

    A mixture NLL's logit gradients (softmax − posterior) sum to zero per agent, so whatever the K
    logits share in how they depend on the parameters cancels in the sum: near 0, a small gradient
    on the parameters is that cancellation, not a weak or missing signal; near 1, the modes push the
    parameters the same way."""
    per_mode = 0.0
    for k in range(logits.shape[1]):
        per_mode += _norm(
            torch.autograd.grad(
                (logits[:, k] * logit_grad[:, k]).sum(), params, retain_graph=True, allow_unused=True
            )
        )
    whole = _norm(
        torch.autograd.grad((logits * logit_grad).sum(), params, retain_graph=True, allow_unused=True)
    )
    return whole / per_mode if per_mode > 0 else float("nan")


def measure_batch(
    model, batch: Batch, multipliers: dict[str, float]
) -> tuple[dict[str, torch.Tensor], float, float]:
    """Each loss term's gradient on the encoder's parameters (one batch, flattened; each term at its
    fixed weight times its balance multiplier, as the training step has it), and the classification
    residual and coherence of that batch."""
    pred = model(batch)
    terms = model.loss_terms(batch, pred)
    grads = {k: g * multipliers.get(k, 1.0) for k, g in encoder_grads(model, terms).items()}
    logit_grad = classification_logit_grad(pred, batch)  # coherence does not depend on its scale
    coherence = logit_coherence(pred.pi, logit_grad, encoder_params(model))
    return grads, classification_residual(logit_grad), coherence


def signal_norm(grad_sum: torch.Tensor, sq_norm_sum: float, n: int) -> float:
    """‖E g‖ estimated from n batch gradients g_i drawn at the same weights: the mean of ⟨g_i, g_j⟩
    over pairs i ≠ j, (‖Σ g_i‖² − Σ ‖g_i‖²) / (n (n − 1)), is unbiased for ‖E g‖² because the batches'
    noises are independent; 0 where the estimate is negative (the noise hides the signal).

    One batch's norm ‖g_i‖ mixes that signal with the batch's noise: where the noise dominates (small
    batches, or the classification term, whose logits' contributions mostly cancel), equal batch
    norms are equal noise, not equal pushes on the encoder."""
    if n < 2:
        return float("nan")
    est = (float(grad_sum.pow(2).sum()) - sq_norm_sum) / (n * (n - 1))
    return math.sqrt(max(est, 0.0))


@torch.no_grad()
def first_second_errors(model, scenes, horizon: int, batch_size: int = 32) -> tuple[float, float]:
    """(min-over-modes error at 1 s, minFDE_6 at the horizon) on the focal agents of ``scenes``."""
    model.eval()
    at_1s, fde = [], []
    loader = DataLoader(
        scenes, batch_size=batch_size, collate_fn=functools.partial(Batch.collate, horizon=horizon)
    )
    for b in loader:
        pred = model(b)
        rows = b.focal_index
        err = torch.linalg.vector_norm(pred.loc[rows] - b.target[rows].unsqueeze(1), dim=-1)  # (S, K, F)
        ok1, okf = b.target_valid[rows, 9], b.target_valid[rows, -1]
        at_1s += err[:, :, 9].min(-1).values[ok1].tolist()
        fde += err[:, :, -1].min(-1).values[okf].tolist()
    model.train()
    return float(np.mean(at_1s)), float(np.mean(fde))


def _next(batches, loader):
    """The next batch, starting a new pass over ``loader`` when one ends."""
    batch = next(batches, None)
    if batch is None:
        batches = iter(loader)
        batch = next(batches)
    return batch, batches


def measure_point(model, batches, loader, n: int, multipliers: dict[str, float]):
    """Each term's mean encoder gradient norm and signal over ``n`` batches, with the classification
    residual and coherence: (means, signals, residual, coherence, batches)."""
    per_term: dict[str, list[float]] = {}
    grad_sums: dict[str, torch.Tensor] = {}
    residuals: list[float] = []
    coherences: list[float] = []
    for _ in range(n):
        batch, batches = _next(batches, loader)
        grads, residual, coherence = measure_batch(model, batch, multipliers)
        for k, g in grads.items():
            per_term.setdefault(k, []).append(float(g.norm()))
            grad_sums[k] = grad_sums[k] + g if k in grad_sums else g.clone()
        residuals.append(residual)
        coherences.append(coherence)
    means = {k: float(np.mean(v)) for k, v in per_term.items()}
    signal = {k: signal_norm(grad_sums[k], float(np.sum(np.square(per_term[k]))), n) for k in per_term}
    return means, signal, float(np.mean(residuals)), float(np.nanmean(coherences)), batches


def spread(values: dict[str, float]) -> tuple[float, str, str]:
    """Largest / smallest of the positive values, and which terms those are."""
    live = {k: v for k, v in values.items() if v > 0}
    hi, lo = max(live, key=live.get), min(live, key=live.get)
    return live[hi] / live[lo], hi, lo


def print_point(
    steps: int,
    norms: list[float],
    was_clipped: list[bool],
    means: dict[str, float],
    spread_of_means: tuple[float, str, str],
    signal: dict[str, float],
    residual: float,
    coherence: float,
    n: int,
    balance: LossBalance | None,
) -> None:
    """What one measuring point found: clipping so far, each term's norm and signal, their spread
    (``spread(means)``), and the classification residual and coherence."""
    clipped = sum(was_clipped)
    print(
        f"after {steps} steps: clipping active on {clipped} of them "
        f"({100 * clipped / max(1, steps):.0f} %; last 50: {100 * np.mean(was_clipped[-50:]):.0f} %); "
        f"median total norm {np.median(norms[-50:]):.2f}"
    )
    for k, v in means.items():
        mult = f"  (balance multiplier {balance.multipliers.get(k, 1.0):.3f})" if balance else ""
        print(f"  {k:14s} encoder grad norm {v:9.4f}, signal |E g| {signal[k]:9.4f}{mult}")
    ratio, hi, lo = spread_of_means
    print(f"  largest / smallest term: {ratio:.2f}x ({hi} / {lo}; aim <= 5x)")
    live = [v for v in signal.values() if v > 0]
    if len(live) == len(signal) and live:
        print(f"  largest / smallest signal |E g| over the {n} batches: {max(live) / min(live):.2f}x")
    else:
        print(f"  signal |E g|: the noise hides it for some term at {n} batches (estimate 0)")
    print(f"  classification residual |softmax(pi) - posterior|_1 per agent: {residual:.3f} (of 2)")
    print(
        "  classification coherence |sum_k G_k| / sum_k |G_k| over the K logits' encoder gradients: "
        f"{coherence:.3f} (0: they cancel, 1: they add up)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--preset", "--config", default="small", help="a preset or a run config TOML")
    ap.add_argument(
        "--horizon-steps",
        dest="horizon",
        type=int,
        default=None,
        help="future 0.1 s steps (default: config's)",
    )
    ap.add_argument("--warmup", type=int, default=150, help="optimizer steps before measuring")
    ap.add_argument(
        "--at",
        type=int,
        nargs="+",
        default=None,
        help="measure after each of these step counts of one run (its schedule spans the largest); "
        "replaces --warmup",
    )
    ap.add_argument("--measure", type=int, default=8, help="batches whose per-term gradients are measured")
    ap.add_argument("--val", type=int, default=200, help="val scenes for the error check (0 = skip)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--balance",
        action="store_true",
        help='train as [train] loss_balance = "grad_norm" does (multipliers re-measured every '
        "--balance-every steps), and measure the terms with those multipliers",
    )
    ap.add_argument("--balance-every", type=int, default=50)
    ap.add_argument("--grad-clip", type=float, default=None, help="override the preset's grad_clip")
    ap.add_argument("--batch", type=int, default=None, help="override the preset's batch size")
    ap.add_argument("--clip-quantile", type=float, default=0.0, help="as [train] grad_clip_quantile")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    points = sorted(set(args.at)) if args.at else [args.warmup]
    total = points[-1]
    run = resolve_config(args.preset)
    args.horizon = args.horizon or run.train.horizon or 60
    t = run.train
    if args.grad_clip is not None:
        t = dataclasses.replace(t, grad_clip=args.grad_clip)
    if args.batch is not None:
        t = dataclasses.replace(t, batch_size=args.batch)
    if args.clip_quantile:
        t = dataclasses.replace(t, grad_clip_quantile=args.clip_quantile)
    overrides = _overrides(args.set)
    cfg = load_dataclass(ModelConfig, {**to_dict(run.model), **overrides}, "--set", "model")
    scenes = open_split(args.data, "train")
    val = open_split(args.data, "val") if args.val else None
    torch.manual_seed(args.seed)
    model = build_model(cfg, num_history=scenes.num_history, horizon=args.horizon)
    opt = torch.optim.AdamW(param_groups(model, t.weight_decay), lr=t.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, cosine_lambda(total, t.warmup_steps))
    loader = DataLoader(
        scenes,
        batch_size=t.batch_size,
        shuffle=True,
        generator=torch.Generator().manual_seed(args.seed),
        collate_fn=functools.partial(Batch.collate, horizon=args.horizon),
    )
    batches = iter(())
    steps = 0
    balance = LossBalance() if args.balance else None
    norms: list[float] = []
    was_clipped: list[bool] = []
    history: list[float] = []  # for --clip-quantile, as the training loop keeps it
    changed = dict(overrides)
    if balance is not None:
        changed["loss_balance"] = f"grad_norm every {args.balance_every}"
    if args.batch is not None:
        changed["batch"] = args.batch
    q = t.grad_clip_quantile
    clip = f"grad_clip_quantile = {q}" if q else f"grad_clip = {t.grad_clip}"
    print(
        f"{cfg.method} {args.preset} horizon {args.horizon} seed {args.seed} {changed or ''}: batch "
        f"{t.batch_size}, lr {t.lr}, warm-up {t.warmup_steps} then cosine over {total} steps, {clip}"
    )
    summary = []
    model.train()
    for point in points:
        while steps < point:
            batch, batches = _next(batches, loader)
            if balance is not None and steps % args.balance_every == 0:
                balance.update(encoder_grad_norms(model, model.loss_terms(batch, model(batch))))
            loss, _ = model.loss(batch, model(batch), balance.weights() if balance is not None else None)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            norm, limit = clip_gradients(model, t, history)
            norms.append(norm)
            was_clipped.append(norm > limit)
            opt.step()
            sched.step()
            steps += 1
        means, signal, residual, coherence, batches = measure_point(
            model, batches, loader, args.measure, balance.weights() if balance else {}
        )
        ratio, hi, lo = spread(means)
        print_point(
            steps,
            norms,
            was_clipped,
            means,
            (ratio, hi, lo),
            signal,
            residual,
            coherence,
            args.measure,
            balance,
        )
        row = [steps, f"{ratio:.1f}x ({hi} / {lo})", f"{100 * np.mean(was_clipped[-50:]):.0f} %"]
        if val is not None:
            err1, fde = first_second_errors(model, Subset(val, range(min(args.val, len(val)))), args.horizon)
            print(
                f"  val ({min(args.val, len(val))} scenes, focal): min-over-modes error at 1 s {err1:.3f} m, "
                f"minFDE_6 {fde:.3f} m"
            )
            row.append(f"{err1:.2f} / {fde:.2f} m")
        summary.append(row)
    if len(points) > 1:
        val_column = " | val 1 s / minFDE_6" if val is not None else ""
        print(f"\nsteps | largest / smallest encoder gradient | clipped (last 50 steps){val_column}")
        for row in summary:
            print(" | ".join(str(c) for c in row))


if __name__ == "__main__":
    main()
