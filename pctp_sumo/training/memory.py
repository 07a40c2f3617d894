"""CPU memory settings for training: keep freed memory in the process, and back large tensors with
huge pages, so that a step's tensors do not page-fault every step.

glibc's malloc serves blocks above its mmap threshold (dynamic, at most 32 MiB) with a fresh
``mmap`` and unmaps them on ``free``, and gives the top of the heap back to the kernel once more
than the trim threshold is free there. A training step allocates and frees the same large tensors
every step, so each step faults their pages in anew: at the ``paper`` preset on 2 cores, batch 4,
1.19 M minor page faults and 4.5 s of system CPU time per 8.3 s step (``docs/performance.md``).
With mmap off for large blocks and trimming only above 2 GiB, freed blocks are reused instead.
The price is a higher peak resident size (``paper``: 8.6 against 7.1 GB), since what a step frees
stays with the process; with huge pages as well, 7.3 GB.

Transparent huge pages (2 MiB instead of 4 KiB) for tensors of 2 MiB and more cut the faults that
remain, and the TLB misses: at ``paper`` 5.7 → 4.5–4.8 s/step on top of the above, ``small`` at
batch 32 about 1.05×, nothing measurable at batch 4 on one thread (``docs/performance.md``). PyTorch's CPU
allocator does this when ``THP_MEM_ALLOC_ENABLE=1``; it reads the variable once, at its first
allocation of that size, so it must be set before the model is built.
"""

from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_MAX = -4
TRIM_THRESHOLD = 2**31 - 1  # bytes of free heap top kept before trimming (mallopt takes an int)
THP_MODE = Path("/sys/kernel/mm/transparent_hugepage/enabled")  # e.g. "always [madvise] never"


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


def use_huge_pages() -> bool:
    """Have PyTorch's CPU allocator put tensors of 2 MiB and more on transparent huge pages (sets
    ``THP_MEM_ALLOC_ENABLE=1`` unless the environment already sets it); False where the kernel has
    them off or the variable says no. Effective only before the process's first such allocation."""
    try:
        if "[never]" in THP_MODE.read_text():
            return False
    except OSError:
        return False
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")
    return os.environ["THP_MEM_ALLOC_ENABLE"] == "1"
