"""Keep freed CPU memory in the process, so that a step's tensors do not page-fault every step.

glibc's malloc serves blocks above its mmap threshold (dynamic, at most 32 MiB) with a fresh
``mmap`` and unmaps them on ``free``, and gives the top of the heap back to the kernel once more
than the trim threshold is free there. A training step allocates and frees the same large tensors
every step, so each step faults their pages in anew: at the ``paper`` preset on 2 cores, batch 4,
1.19 M minor page faults and 4.5 s of system CPU time per 8.3 s step (``benchmarks/SPEED_PLAN.md``).
With mmap off for large blocks and trimming only above 2 GiB, freed blocks are reused instead.
The price is a higher peak resident size (``paper``: 8.6 against 7.3 GB), since what a step frees
stays with the process.
"""

from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # bytes of free heap top kept before trimming (mallopt takes an int)


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to keep freed memory for reuse; False where it could not (not Linux, or
    a C library without a working ``mallopt``, e.g. musl's stub)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
