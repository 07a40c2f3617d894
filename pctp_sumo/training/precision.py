"""Training precision: which one a device can train in, the forward's autocast, the float32 loss.

``train.precision`` is ``fp32``, ``bf16``, ``fp16`` (CUDA only, with loss scaling) or ``auto``.
"""

from __future__ import annotations

import contextlib
import dataclasses
from typing import Any

import torch

from pctp_sumo.errors import PctpError
from pctp_sumo.training.config import PRECISIONS


def check_precision(precision: str, device: torch.device) -> None:
    """A ``PctpError`` for a precision this device cannot train in."""
    if precision not in PRECISIONS:
        raise PctpError(f"train.precision {precision!r}: expected one of {', '.join(PRECISIONS)}")
    if precision == "fp16" and device.type != "cuda":
        raise PctpError("train.precision = 'fp16' needs --device cuda; on CPU use 'bf16' or 'fp32'")
    if precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise PctpError(f"train.precision = 'bf16': {torch.cuda.get_device_name(device)} has no bf16")


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 matrices natively: a CUDA card with bf16, or a CPU with AMX
    tiles (AVX-512 or AVX2 alone convert to float32 inside the kernel)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    amx = getattr(torch.cpu, "_is_amx_tile_supported", None)  # private in torch 2.x: guarded
    return device.type == "cpu" and amx is not None and bool(amx())


def resolve_precision(precision: str, device: torch.device) -> str:
    """The precision a run trains in: ``"auto"`` is bf16 where the device has native bf16 matmuls and
    fp32 elsewhere. No preset uses it by default: on CPU it has not measured faster in training. On
    an AVX2-only AMD EPYC bf16 made the step 1.4× slower; with AMX (Intel Xeon, 2 cores) bf16 matmuls
    run 4–10× faster, but in one-model processes the whole ``paper`` step measured 1.0× fp32 and the
    ``small`` one slower (``benchmarks/bench_train.py --precision bf16 --versus-precision fp32``).
    On a CUDA card it is the precision to try first."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16(device) else "fp32"


def autocast(device: torch.device, precision: str):
    """The forward pass's autocast context (none for fp32): matmuls in the low precision, weights
    and their gradients stay float32 (the master copy AdamW updates)."""
    precision = resolve_precision(precision, device)
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16 if precision == "bf16" else torch.float16)


def to_float32(obj: Any) -> Any:
    """``obj`` (a Prediction, or tensors in dataclasses/lists/tuples) with floating tensors as float32,
    so that the loss is computed in full precision whatever the forward's autocast produced."""
    if isinstance(obj, torch.Tensor):
        return obj.float() if obj.is_floating_point() else obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(
            obj, **{f.name: to_float32(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
        )
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_float32(x) for x in obj)
    return obj
