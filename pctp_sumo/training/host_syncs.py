"""Count the calls that make the host wait for the device (GPU → CPU syncs), on any device.

On CUDA, ``torch.cuda.set_sync_debug_mode`` reports the syncs themselves; on the CPU nothing syncs,
so ``CountHostSyncs`` counts the calls that would: a tensor read as a Python number or bool
(``item``, ``float``/``int``/``bool``, ``tolist``), ops whose output size depends on the values
(``nonzero``, ``unique``, ``masked_select``, ``repeat_interleave`` without ``output_size``, boolean
indexing) and copies to the host (``cpu``, ``numpy``). The count is the same on every device, so a
CPU test can bound what a GPU step waits for.
"""

from __future__ import annotations

import collections
import traceback
from typing import Any

import torch
from torch.overrides import TorchFunctionMode

_READS = frozenset({"item", "__bool__", "__int__", "__float__", "__index__", "tolist", "cpu", "numpy"})
_SIZED = frozenset({"nonzero", "unique", "unique_consecutive", "masked_select", "argwhere"})
_INDEXING = frozenset({"__getitem__", "__setitem__", "index_put_", "index_put"})


def _is_bool_index(args: tuple[Any, ...]) -> bool:
    if len(args) < 2:
        return False
    index = args[1] if isinstance(args[1], (tuple, list)) else (args[1],)
    return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in index)


def _tensor_repeats(args: tuple[Any, ...], kwargs: dict[str, Any]) -> bool:
    """``repeat_interleave`` with per-element repeats and no ``output_size``: its size is a sum."""
    repeats = kwargs.get("repeats", args[1] if len(args) > 1 else args[0] if args else None)
    return isinstance(repeats, torch.Tensor) and repeats.numel() > 1 and kwargs.get("output_size") is None


def _caller() -> str:
    """'file:line' of the innermost pctp_sumo frame on the stack (else the innermost frame)."""
    stack = traceback.extract_stack()[:-2]
    ours = [f for f in stack if "/pctp_sumo/" in f.filename and not f.filename.endswith("host_syncs.py")]
    frame = (ours or stack)[-1]
    return f"{frame.filename.rsplit('/pctp_sumo/', 1)[-1]}:{frame.lineno}"


class CountHostSyncs(TorchFunctionMode):
    """``with CountHostSyncs() as c: ...`` → ``c.total`` and ``c.where`` (a Counter of
    (call, 'file:line') of the calling frame, in pctp_sumo's own code where it is the caller)."""

    def __init__(self) -> None:
        super().__init__()
        self.where: collections.Counter[tuple[str, str]] = collections.Counter()

    @property
    def total(self) -> int:
        return sum(self.where.values())

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        name = getattr(func, "__name__", "")
        if (
            name in _READS
            or name in _SIZED
            or (name == "repeat_interleave" and _tensor_repeats(args, kwargs))
            or (name in _INDEXING and _is_bool_index(args))
        ):
            self.where[(name, _caller())] += 1
        return func(*args, **kwargs)
