"""The objects a run steps (model as called, optimizer, schedule, scaler, loader) and each epoch's
batches."""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler

from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import SceneCache
from pctp_sumo.training import distributed as D
from pctp_sumo.training.balance import LossBalance
from pctp_sumo.training.config import TrainConfig, loader_workers
from pctp_sumo.training.ema import WeightAverage
from pctp_sumo.training.optim import lr_lambda, param_groups
from pctp_sumo.training.torch_compile import compiled


@dataclass
class Fit:
    """The objects one training run steps: ``net`` is ``model`` as called (DDP and/or compiled)."""

    model: torch.nn.Module
    net: Any
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    scaler: torch.amp.GradScaler
    loader: DataLoader
    sampler: DistributedSampler
    steps_per_epoch: int  # optimizer steps in one epoch (train.steps_per_epoch, or a full pass)
    balance: LossBalance | None  # train.loss_balance = "grad_norm": the loss terms' multipliers
    ema: WeightAverage | None = None  # train.ema > 0: the weight average that val and scoring use


def setup_fit(
    model: torch.nn.Module, train_set: SceneCache, horizon: int, t: TrainConfig, info: D.DistInfo, log
) -> Fit:
    per_rank = t.batch_size // info.world_size
    workers = loader_workers(t, info.device.type)
    sampler = DistributedSampler(
        train_set, num_replicas=info.world_size, rank=info.rank, shuffle=True, seed=t.seed, drop_last=False
    )
    loader = DataLoader(
        train_set,
        batch_size=per_rank,
        sampler=sampler,
        collate_fn=functools.partial(Batch.collate, horizon=horizon),
        num_workers=workers,
        persistent_workers=workers > 0,
        pin_memory=t.pin_memory and info.device.type == "cuda",
    )
    # fused: one kernel per step for all parameters instead of ~10 ops per parameter tensor
    optimizer = torch.optim.AdamW(param_groups(model, t.weight_decay), lr=t.lr, fused=True)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_lambda(t, epoch_steps(t, len(loader))))
    # fp16 needs loss scaling (its range is narrow); bf16 has float32's range and does not.
    scaler = torch.amp.GradScaler(info.device.type, enabled=t.precision == "fp16")
    # Every method uses all its parameters in each step (checked for all methods and ablations).
    net: Any = DistributedDataParallel(model) if info.enabled else model
    if t.compile:
        net = compiled(net, log.info)
    balance = LossBalance() if t.loss_balance == "grad_norm" else None
    ema = WeightAverage(model, t.ema) if t.ema > 0 else None
    return Fit(
        model, net, optimizer, scheduler, scaler, loader, sampler, epoch_steps(t, len(loader)), balance, ema
    )


def epoch_steps(t: TrainConfig, batches_per_pass: int) -> int:
    """Optimizer steps per epoch: ``train.steps_per_epoch`` if set, else one pass over the split."""
    return t.steps_per_epoch or batches_per_pass


def epoch_batches(fit: Fit, epoch: int, stop: int) -> Iterator[Batch]:
    """The epoch's first ``stop`` batches (``steps_per_epoch``, or fewer in a last epoch that
    ``train.steps`` cuts short): the start of this epoch's shuffle, continued by further shuffles
    (seeded by epoch and pass) when an epoch is longer than one pass."""

    def passes() -> Iterator[Batch]:
        for k in itertools.count():
            fit.sampler.set_epoch(epoch if k == 0 else epoch * 1_000_003 + k)
            yield from fit.loader

    return itertools.islice(passes(), stop)
