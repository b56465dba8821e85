"""Process-wide CPU settings of the fast path: one thread per usable core, and a malloc that keeps memory.

glibc returns every freed block above its mmap threshold (≤ 32 MiB) to the kernel, so each forward pass
maps hundreds of MB afresh and page-faults on first touch: ≈130 k minor faults per lite 576×960 forward
measured here. Raising the mmap and trim thresholds lets the allocator reuse those blocks (0 faults).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from dataclasses import dataclass

import torch

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
#: glibc's largest accepted mmap threshold on 64-bit systems
_MMAP_THRESHOLD_MAX = 32 * 1024 * 1024


@dataclass(frozen=True)
class CpuSettings:
    """What :func:`configure_cpu` set: ``threads`` used by torch, ``malloc_tuned`` (glibc thresholds raised)."""

    threads: int
    malloc_tuned: bool


def usable_cores() -> int:
    """Cores this process may run on (CPU affinity / cgroup-pinned set), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _tune_glibc_malloc() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_MAX) == 1
    ok &= mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) == 1
    ok &= mallopt(_M_TOP_PAD, 64 * 1024 * 1024) == 1
    return bool(ok)


_settings: CpuSettings | None = None


def configure_cpu(threads: int | None = None) -> CpuSettings:
    """Set torch's intra-op threads (``threads`` or every usable core) and tune glibc malloc, once per process.

    Calling again with another ``threads`` only changes the thread count.
    """
    global _settings
    wanted = threads or usable_cores()
    if torch.get_num_threads() != wanted:
        torch.set_num_threads(wanted)
    tuned = _settings.malloc_tuned if _settings is not None else _tune_glibc_malloc()
    _settings = CpuSettings(threads=torch.get_num_threads(), malloc_tuned=tuned)
    return _settings
