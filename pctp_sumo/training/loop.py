"""``train``: one readable training loop (nanoGPT-style) for every method.

Per epoch: a seeded shuffle of the train split (``DistributedSampler`` with ``set_epoch``, also for one
process, so the order depends only on seed and epoch), AdamW steps on ``model.loss`` under a per-step
cosine schedule, then the val split's AV2 metrics on the focal agents (rank 0), a row in ``log.csv``,
and atomic ``last.pt`` / ``best.pt`` (lowest val ``brier_minFDE_6``). ``resume=True`` restores model,
optimizer, scheduler, RNG and log from ``last.pt`` and goes on at the next epoch, so the curve is the
one an uninterrupted run draws. A non-finite loss stops the run with a ``PctpError`` naming the epoch
and step; ``last.pt``/``best.pt`` from the last finished epoch stay as they were.

Methods with no weights (``cv``) are evaluated once and checkpointed, not fitted.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from pctp_sumo import __version__
from pctp_sumo.config import to_dict
from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import SceneCache, open_split
from pctp_sumo.errors import PctpError
from pctp_sumo.training import distributed as D
from pctp_sumo.training.checkpoint import (
    BEST,
    LAST,
    load_checkpoint,
    save_checkpoint,
    write_json,
    write_log_csv,
)
from pctp_sumo.training.config import RunConfig, resolve_config
from pctp_sumo.training.predict import collect_predictions, read_run_config

BEST_METRIC = "brier_minFDE_6"
_DECAY_MODULES = (torch.nn.Linear, torch.nn.GRU, torch.nn.LSTM, torch.nn.RNN, torch.nn.MultiheadAttention)


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """AdamW groups as QCNet's: decay on Linear/GRU/attention weights, none on biases, norms,
    embeddings (Fourier frequencies included) and free parameters such as learnt initial states."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if not p.requires_grad:
                continue
            (decay if isinstance(module, _DECAY_MODULES) and "weight" in name else no_decay).append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def cosine_lambda(total_steps: int, warmup_steps: int):
    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return f


def _versions() -> dict[str, str]:
    return {
        "pctp_sumo": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def _logger(out: Path, enabled: bool) -> logging.Logger:
    log = logging.getLogger(f"pctp_sumo.train.{out.resolve()}")
    log.setLevel(logging.INFO)
    log.propagate = False
    for h in list(log.handlers):
        log.removeHandler(h)
        h.close()
    if enabled:
        h = logging.FileHandler(out / "train.log")
        h.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
        log.addHandler(h)
    else:
        log.addHandler(logging.NullHandler())
    return log


def _tensorboard(out: Path, enabled: bool):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(out / "tensorboard"))


def _open_data(data: Path, run: RunConfig, info: D.DistInfo, progress: bool) -> tuple[SceneCache, SceneCache]:
    """Rank 0 builds the caches, then every rank opens its own lazy view."""
    t = run.train
    kw = dict(workers=t.cache_workers or None)
    if info.is_main:
        for split in ("train", t.val_split):
            open_split(data, split, t.num_history, progress=progress, **kw)
    D.barrier(info)
    return (
        open_split(data, "train", t.num_history, **kw),
        open_split(data, t.val_split, t.num_history, **kw),
    )


def _evaluate(model, val: SceneCache, horizon: int, run: RunConfig, device) -> dict[str, float]:
    from pctp_sumo.evaluation.metrics import compute_metrics

    # Evaluation must not move the training RNG (its DataLoader draws a seed), or a resumed run would
    # continue from another random state than the uninterrupted one.
    with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
        preds = collect_predictions(model, val, horizon, batch_size=run.train.val_batch_size, device=device)
    metrics = compute_metrics(preds.loc, preds.prob, preds.target, preds.target_valid, ks=(1, 6))
    return {f"val_{k}": float(v) for k, v in metrics.items()}


def _check_resume(out: Path, data: Path, horizon: int, caches: list[SceneCache]) -> None:
    _, info = read_run_config(out)
    # The cache folder names carry a key over the scenario files: a changed dataset changes them.
    saved = info.get("data_caches", {})
    now = {"train": caches[0].folder.name, "val": caches[1].folder.name}
    if saved and saved != now:
        raise PctpError(
            f"{out / 'config.json'}: the dataset in {data} changed since this run started "
            f"(feature caches {saved} → {now}); start a new --out"
        )
    if Path(info["data"]) != data.resolve():
        raise PctpError(f"{out / 'config.json'}: run was trained on {info['data']}, not {data.resolve()}")
    if info["horizon"] != horizon:
        raise PctpError(f"{out / 'config.json'}: run horizon is {info['horizon']}, not {horizon}")


def train(
    data: str | Path,
    config: str | Path | RunConfig = "small",
    out: str | Path = "runs/run",
    horizon: int | None = None,
    device: str = "cpu",
    seed: int | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Train (or, with ``resume``, continue) a run in ``out``; return the run folder."""
    from pctp_sumo.model import build_model

    data, out = Path(data), Path(out)
    if resume and (out / "config.json").is_file():
        # A resumed run keeps its own config; only a contradicting horizon/seed is an error.
        run, saved = read_run_config(out)
        for name, given in (("horizon", horizon), ("seed", seed)):
            if given is not None and given != saved[name]:
                raise PctpError(
                    f"{out / 'config.json'}: --resume with {name} {given}, the run has {saved[name]}"
                )
        run = dataclasses.replace(run, train=dataclasses.replace(run.train, horizon=saved["horizon"]))
    else:
        run = resolve_config(config, horizon=horizon, seed=seed)
    info = D.setup(device)
    try:
        return _train(data, run, out, info, resume, progress, build_model)
    finally:
        D.cleanup(info)


def _train(
    data: Path, run: RunConfig, out: Path, info: D.DistInfo, resume: bool, progress: bool, build_model
) -> Path:
    t = run.train
    if t.batch_size % info.world_size:
        raise PctpError(f"train.batch_size = {t.batch_size} is not divisible by {info.world_size} processes")
    ckpt_dir = out / "checkpoints"
    if resume and not (ckpt_dir / LAST).is_file():
        raise PctpError(f"{ckpt_dir / LAST}: nothing to resume (no last checkpoint in {out})")
    if not resume and (ckpt_dir / LAST).is_file():
        raise PctpError(f"{out}: run folder already has checkpoints; pass --resume or choose a new --out")
    torch.set_num_threads(t.threads or max(1, (os.cpu_count() or 1) // info.world_size))

    train_set, val_set = _open_data(data, run, info, progress and info.is_main)
    horizon = t.horizon if t.horizon is not None else train_set.num_future
    for split, ds in (("train", train_set), (t.val_split, val_set)):
        if horizon > ds.num_future:
            raise PctpError(
                f"{data / split}: horizon {horizon} exceeds the {ds.num_future} recorded future steps"
            )
    if resume:
        _check_resume(out, data, horizon, [train_set, val_set])
    # A model that cannot be built (e.g. pivots that do not divide the horizon) fails before any write.
    torch.manual_seed(t.seed)
    model = build_model(run.model, num_history=t.num_history, horizon=horizon).to(info.device)
    n_params = sum(p.numel() for p in model.parameters())
    trainable = bool(getattr(model, "trainable", True)) and n_params > 0

    if info.is_main:
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_json(
                out / "config.json",
                {
                    **to_dict(run),
                    "data": str(data.resolve()),
                    "horizon": horizon,
                    "num_history": t.num_history,
                    "data_caches": {"train": train_set.folder.name, "val": val_set.folder.name},
                    "seed": t.seed,
                    "world_size": info.world_size,
                    "device": str(info.device.type),
                    "num_parameters": n_params,
                    "versions": _versions(),
                    "command": " ".join(sys.argv),
                },
            )
    log = _logger(out, info.is_main)
    log.info(
        f"{'resume' if resume else 'start'}: {run.preset} {run.model.method}, {n_params} parameters, "
        f"horizon {horizon}, {len(train_set)} train / {len(val_set)} val scenes, "
        f"{info.world_size} process(es) on {info.device}"
    )

    if not trainable:
        return _evaluate_only(model, val_set, horizon, run, out, info, log)

    per_rank = t.batch_size // info.world_size
    sampler = DistributedSampler(
        train_set, num_replicas=info.world_size, rank=info.rank, shuffle=True, seed=t.seed, drop_last=False
    )
    loader = DataLoader(
        train_set,
        batch_size=per_rank,
        sampler=sampler,
        collate_fn=functools.partial(Batch.collate, horizon=horizon),
        num_workers=t.num_workers,
        persistent_workers=t.num_workers > 0,
    )
    steps_per_epoch = len(loader)
    optimizer = torch.optim.AdamW(param_groups(model, t.weight_decay), lr=t.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, cosine_lambda(t.epochs * steps_per_epoch, t.warmup_steps)
    )
    start_epoch, step, best, rows = 0, 0, math.inf, []
    if resume:
        ckpt = load_checkpoint(ckpt_dir / LAST, map_location=info.device)
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        start_epoch, step, best, rows = ckpt["epoch"], ckpt["step"], ckpt["best"], list(ckpt["log"])
        _set_rng_state(info, ckpt["rng"][info.rank] if info.rank < len(ckpt["rng"]) else ckpt["rng"][0])
    else:
        torch.manual_seed(t.seed + 1 + info.rank)  # dropout streams differ per rank, fixed per seed
    # Every method uses all its parameters in each step (checked for all methods and ablations).
    net = DistributedDataParallel(model) if info.enabled else model
    tb = _tensorboard(out, info.is_main)

    from tqdm import tqdm

    bar = tqdm(
        total=t.epochs * steps_per_epoch,
        initial=start_epoch * steps_per_epoch,
        desc=f"train {run.model.method}",
        unit="step",
        disable=not (progress and info.is_main),
        dynamic_ncols=True,
    )
    for epoch in range(start_epoch, t.epochs):
        t0 = time.perf_counter()
        sampler.set_epoch(epoch)
        net.train()
        sums: dict[str, float] = {}
        n_batches = 0
        for i, batch in enumerate(loader):
            batch = batch.to(info.device)
            pred = net(batch)
            loss, parts = model.loss(batch, pred)
            if D.any_flag(info, not bool(torch.isfinite(loss))):
                bar.close()
                msg = (
                    f"loss is not finite at epoch {epoch + 1}, step {step + 1} (batch {i + 1} of "
                    f"{steps_per_epoch}; parts {parts}); stopped, {ckpt_dir / LAST} from the last "
                    "finished epoch kept"
                )
                log.info(msg)
                raise PctpError(msg)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if t.grad_clip > 0:  # train_clipped in log.csv: the share of steps clipping was active on
                norm = torch.nn.utils.clip_grad_norm_(model.parameters(), t.grad_clip)
                sums["clipped"] = sums.get("clipped", 0.0) + float(norm > t.grad_clip)
            optimizer.step()
            scheduler.step()
            step += 1
            n_batches += 1
            loss_value = float(loss.detach())
            for k, v in {"loss": loss_value, **{k: float(v) for k, v in parts.items()}}.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.update()
            bar.set_postfix(epoch=epoch + 1, loss=f"{loss_value:.3f}", lr=f"{scheduler.get_last_lr()[0]:.2e}")
        keys = sorted(sums)
        totals = D.all_reduce_sum(
            info, torch.tensor([sums[k] for k in keys] + [n_batches], dtype=torch.float64)
        )
        train_means = {f"train_{k}": float(v / totals[-1]) for k, v in zip(keys, totals[:-1])}
        rng = _gather_rng(info)
        if info.is_main:
            row: dict[str, Any] = {"epoch": epoch + 1, "step": step, "lr": float(scheduler.get_last_lr()[0])}
            row.update(train_means)
            is_last = epoch + 1 == t.epochs
            if (epoch + 1) % t.val_every == 0 or is_last:
                row.update(_evaluate(model, val_set, horizon, run, info.device))
            row["time_s"] = time.perf_counter() - t0
            rows.append(row)
            metric = row.get(f"val_{BEST_METRIC}", math.nan)
            improved = math.isfinite(metric) and metric < best
            best = metric if improved else best
            state = {
                "model": model.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "epoch": epoch + 1,
                "step": step,
                "best": best,
                "rng": rng,
                "log": rows,
            }
            save_checkpoint(ckpt_dir / LAST, state)
            if improved:
                save_checkpoint(ckpt_dir / BEST, state)
            write_log_csv(out / "log.csv", rows)
            log.info(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()))
            if tb is not None:
                for k, v in row.items():
                    if isinstance(v, float) and k not in ("time_s",):
                        tb.add_scalar(k.replace("_", "/", 1), v, epoch + 1)
                tb.flush()
        D.barrier(info)
    bar.close()
    if tb is not None:
        tb.close()
    if info.is_main and not (ckpt_dir / BEST).is_file():  # no finite val metric ever: best = last
        save_checkpoint(ckpt_dir / BEST, load_checkpoint(ckpt_dir / LAST))
    log.info("done")
    _close(log)
    return out


def _close(log: logging.Logger) -> None:
    for h in list(log.handlers):  # many runs in one process (sweeps): do not keep files open
        log.removeHandler(h)
        h.close()


def _rng_state(info: D.DistInfo) -> torch.Tensor:
    """This process's torch RNG state (CPU, plus its CUDA device's appended when on GPU)."""
    state = torch.get_rng_state()
    if info.device.type == "cuda":
        state = torch.cat([state, torch.cuda.get_rng_state(info.device)])
    return state


def _set_rng_state(info: D.DistInfo, state: torch.Tensor) -> None:
    n = torch.get_rng_state().numel()
    torch.set_rng_state(state[:n])
    if info.device.type == "cuda" and state.numel() > n:
        torch.cuda.set_rng_state(state[n:], info.device)


def _gather_rng(info: D.DistInfo) -> list[torch.Tensor]:
    if not info.enabled:
        return [_rng_state(info)]
    import torch.distributed as dist

    states: list[Any] = [None] * info.world_size
    dist.all_gather_object(states, _rng_state(info))
    return states


def _evaluate_only(model, val_set, horizon, run, out, info, log) -> Path:
    if info.is_main:
        row: dict[str, Any] = {"epoch": 0, "step": 0, "lr": 0.0}
        t0 = time.perf_counter()
        row.update(_evaluate(model, val_set, horizon, run, info.device))
        row["time_s"] = time.perf_counter() - t0
        state = {
            "model": model.state_dict(),
            "epoch": 0,
            "step": 0,
            "best": row.get(f"val_{BEST_METRIC}", math.nan),
            "rng": [torch.get_rng_state()],
            "log": [row],
        }
        for name in (LAST, BEST):
            save_checkpoint(out / "checkpoints" / name, state)
        write_log_csv(out / "log.csv", [row])
        log.info(
            f"{run.model.method} has no weights: evaluated only; "
            + " ".join(f"{k}={v:.4g}" for k, v in row.items() if isinstance(v, float))
        )
    D.barrier(info)
    _close(log)
    return out
