"""Multi-process training under ``torchrun``: process-group set-up and the few collectives the loop uses.

``torchrun --nproc_per_node N -m pctp_sumo.cli train ...`` sets ``RANK``/``WORLD_SIZE``/``LOCAL_RANK``;
without them this is a single process and every helper is a no-op. Backend: gloo on CPU, NCCL on GPU
(one card per process, by ``LOCAL_RANK``); ``--device cuda:N`` puts every process on card N under gloo.
"""

from __future__ import annotations

import datetime
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, TypeVar

import torch
import torch.distributed as dist

from pctp_sumo.errors import PctpError

# How long a collective may wait for the other processes. Rank 0 alone builds the feature caches and
# runs validation while the others wait in ``on_main``'s broadcast; a cache build on a large split
# takes far longer than NCCL's default 10 minutes, so the limit is generous. A failure on rank 0 does
# not wait for it: ``on_main`` tells every process at once.
COLLECTIVE_TIMEOUT: Final = datetime.timedelta(hours=3)

T = TypeVar("T")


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
    shared_card = False
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise PctpError(f"--device {device}: CUDA is not available in this torch build/machine")
        index = torch.device(device).index
        # several processes: each its LOCAL_RANK's card, unless one card is named (cuda:N), which they
        # then share under gloo (NCCL refuses two ranks on one GPU): for testing DDP on one card
        shared_card = world > 1 and index is not None
        dev = torch.device("cuda", local if world > 1 and index is None else (index or 0))
        torch.cuda.set_device(dev)
    elif device == "cpu":
        dev = torch.device("cpu")
    else:
        raise PctpError(f"--device {device!r}: expected cpu or cuda")
    if world > 1 and not dist.is_initialized():
        nccl = dev.type == "cuda" and not shared_card
        dist.init_process_group(
            "nccl" if nccl else "gloo",
            timeout=COLLECTIVE_TIMEOUT,
            device_id=dev if nccl else None,  # binds NCCL's communicator to this card
        )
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


def on_main(info: DistInfo, work: Callable[[], T], what: str) -> T | None:
    """Run ``work`` on rank 0 while the other processes wait, then tell every process whether it
    failed: rank 0 re-raises its own error, the others raise one ``PctpError`` line naming rank 0's
    (so that no process waits in a collective for a rank that has stopped). Returns ``work``'s value
    on rank 0, None elsewhere."""
    if not info.enabled:
        return work()
    result: T | None = None
    error: BaseException | None = None
    if info.is_main:
        try:
            result = work()
        except Exception as e:  # any failure: the others must hear of it
            error = e
    box = [
        None
        if error is None
        else f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}"
    ]
    dist.broadcast_object_list(box, src=0)
    if error is not None:
        raise error
    if box[0] is not None:
        raise PctpError(f"rank 0 failed while {what} ({box[0]}); rank {info.rank} stopped too")
    return result
