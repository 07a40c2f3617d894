"""The torch RNG state of each process, saved in ``last.pt`` so that a resumed run draws the same
random numbers (dropout, shuffles) as an uninterrupted one."""

from __future__ import annotations

from typing import Any

import torch

from pctp_sumo.errors import PctpError
from pctp_sumo.training import distributed as D


def rng_state(info: D.DistInfo) -> torch.Tensor:
    """This process's torch RNG state (CPU, plus its CUDA device's appended when on GPU)."""
    state = torch.get_rng_state()
    if info.device.type == "cuda":
        state = torch.cat([state, torch.cuda.get_rng_state(info.device)])
    return state


def set_rng_state(info: D.DistInfo, state: torch.Tensor) -> None:
    """Restore ``rng_state``'s tensor (a CPU ``uint8`` tensor, as saved)."""
    if state.device.type != "cpu" or state.dtype != torch.uint8:
        raise PctpError(f"RNG state must be a CPU uint8 tensor, got {state.dtype} on {state.device}")
    n = torch.get_rng_state().numel()
    torch.set_rng_state(state[:n])
    if info.device.type == "cuda" and state.numel() > n:
        torch.cuda.set_rng_state(state[n:], info.device)


def gather_rng(info: D.DistInfo) -> list[torch.Tensor]:
    if not info.enabled:
        return [rng_state(info)]
    import torch.distributed as dist

    states: list[Any] = [None] * info.world_size
    dist.all_gather_object(states, rng_state(info))
    return states
