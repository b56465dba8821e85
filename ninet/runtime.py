"""Where and how a model runs: the device, the precision (autocast, memory format) and the CPU settings of
the fast path (one thread per usable core, and a malloc that keeps memory).

Precision: bf16 autocast + channels_last on CPUs with native bf16 (AMX/AVX512-BF16), bf16 or fp16 (with a
GradScaler, in training) on CUDA, fp32 otherwise.

glibc returns every freed block above its mmap threshold (≤ 32 MiB) to the kernel, so each forward pass
maps hundreds of MB afresh and page-faults on first touch: ≈130 k minor faults per lite 576×960 forward
measured here. Raising the mmap and trim thresholds lets the allocator reuse those blocks (0 faults).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import torch

from ninet.errors import ConfigError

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

    Raises:
        ConfigError: ``threads`` below 1.
    """
    global _settings
    if threads is not None and threads < 1:
        raise ConfigError(f"--threads {threads}: must be at least 1 (or leave it out: every usable core, {usable_cores()})")
    wanted = threads or usable_cores()
    if torch.get_num_threads() != wanted:
        torch.set_num_threads(wanted)
    tuned = _settings.malloc_tuned if _settings is not None else _tune_glibc_malloc()
    _settings = CpuSettings(threads=torch.get_num_threads(), malloc_tuned=tuned)
    return _settings


# -- device and precision --------------------------------------------------------------------------


#: the precision names every command and predictor accepts
PRECISIONS = ("auto", "fp32", "bf16", "fp16")
#: the device names: "cuda:N" is also accepted
DEVICES = ("auto", "cpu", "cuda")


def check_precision(name: str) -> str:
    """``name`` if it is one of :data:`PRECISIONS`.

    Raises:
        ConfigError: any other name ("fp8", "xyz"): one line listing the known ones.
    """
    if name not in PRECISIONS:
        raise ConfigError(f"--precision {name}: unknown precision; choose {', '.join(PRECISIONS)}")
    return name


def resolve_device(name: str) -> torch.device:
    """"auto" → cuda if available, else cpu; "cpu", "cuda", "cuda:N" as they are.

    Raises:
        ConfigError: an unknown name ("tpu", "cuda:x"), CUDA asked for without a CUDA device, or
            "cuda:N" beyond the devices there are.
    """
    text = str(name).strip().lower()
    kind, colon, index = text.partition(":")
    if kind not in DEVICES or (colon and (kind != "cuda" or not index.isdigit())):
        raise ConfigError(f"--device {name}: unknown device; choose auto, cpu, cuda or cuda:N")
    if kind == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"--device {name}: no CUDA device is available (torch {torch.__version__})")
        if index and int(index) >= torch.cuda.device_count():
            last = torch.cuda.device_count() - 1
            raise ConfigError(f"--device {name}: no such CUDA device (this machine has {'cuda:0' if last == 0 else f'cuda:0…cuda:{last}'})")
    return torch.device(text)


def cpu_flags() -> frozenset[str] | None:
    """The CPU's instruction-set flags (Linux ``/proc/cpuinfo``: ``flags`` on x86, ``Features`` on Arm);
    None where they cannot be read."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("flags", "Features"):
                return frozenset(value.split())
    except OSError:
        pass
    return None


#: x86 flags of native bf16 arithmetic; without them oneDNN still "supports" bf16 on AVX-512 by emulating
#: it, about 3× slower than fp32 (measured on a 2-core AVX-512 Xeon without them: demo network 83 s vs 28 s)
NATIVE_BF16_FLAGS = frozenset({"amx_bf16", "avx512_bf16"})


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bf16 natively: oneDNN has a bf16 path and, where the flags can be read on x86,
    the CPU has AMX-BF16 or AVX512-BF16 (not oneDNN's emulation on plain AVX-512)."""
    try:
        supported = bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False
    flags = cpu_flags()
    if supported and flags is not None and "avx512f" in flags:  # x86 with AVX-512: emulated unless flagged
        return bool(NATIVE_BF16_FLAGS & flags)
    return supported


def resolve_precision(name: str, device: torch.device) -> str:
    """"auto" → bf16 where the device runs it natively (fp16 on CUDA without bf16), else fp32.

    Raises:
        ConfigError: a name that is not one of :data:`PRECISIONS` (:func:`check_precision`), fp16 on CPU.
    """
    check_precision(name)
    if name == "auto":
        if device.type == "cuda":
            return "bf16" if torch.cuda.is_bf16_supported() else "fp16"
        return "bf16" if cpu_has_bf16() else "fp32"
    if name == "fp16" and device.type == "cpu":
        raise ConfigError("--precision fp16 needs CUDA; on CPU use bf16 or fp32")
    return name


def autocast(precision: str, device: torch.device):
    """The autocast context of ``precision`` (a no-op for fp32)."""
    if precision == "fp32":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if precision == "bf16" else torch.float16
    return torch.autocast(device.type, dtype=dtype)


def memory_format(precision: str, device: torch.device) -> torch.memory_format:
    """channels_last where it pays (bf16 on CPU: oneDNN's fast convolutions; any CUDA run)."""
    return torch.channels_last if precision != "fp32" or device.type == "cuda" else torch.contiguous_format
