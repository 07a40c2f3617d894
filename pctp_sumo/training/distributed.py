"""Multi-process training under ``torchrun``: process-group set-up and the few collectives the loop uses.

``torchrun --nproc_per_node N -m pctp_sumo.cli train ...`` sets ``RANK``/``WORLD_SIZE``/``LOCAL_RANK``;
without them this is a single process and every helper is a no-op. Backend: gloo on CPU, NCCL on GPU.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from pctp_sumo.errors import PctpError


@dataclass(frozen=True)
class DistInfo:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def setup(device: str) -> DistInfo:
    """Resolve the device and join the process group when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise PctpError(f"--device {device}: CUDA is not available in this torch build/machine")
        dev = torch.device("cuda", local if world > 1 else (torch.device(device).index or 0))
        torch.cuda.set_device(dev)
    elif device == "cpu":
        dev = torch.device("cpu")
    else:
        raise PctpError(f"--device {device!r}: expected cpu or cuda")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return DistInfo(rank, world, local, dev)


def cleanup(info: DistInfo) -> None:
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def all_reduce_sum(info: DistInfo, values: torch.Tensor) -> torch.Tensor:
    """Sum a tensor over processes (on the collective's device); returned on the CPU."""
    if not info.enabled:
        return values
    dev = info.device if info.device.type == "cuda" else torch.device("cpu")
    t = values.to(dev)
    dist.all_reduce(t)
    return t.cpu()


def any_flag(info: DistInfo, flag: bool) -> bool:
    """True on every process if it is True on any (so that all stop together on a NaN)."""
    if not info.enabled:
        return flag
    return bool(all_reduce_sum(info, torch.tensor([float(flag)], dtype=torch.float64))[0] > 0)


def broadcast_object(info: DistInfo, obj: object) -> object:
    if not info.enabled:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]
