"""Device and precision choice: bf16 autocast + channels_last on CPUs with native bf16 (AMX/AVX512-BF16),
bf16 or fp16 (with a GradScaler) on CUDA, fp32 otherwise."""

from __future__ import annotations

import contextlib

import torch

from ninet.errors import ConfigError


def resolve_device(name: str) -> torch.device:
    """"auto" → cuda if available, else cpu; "cuda" without a GPU → ConfigError."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: no CUDA device is available (torch {torch.__version__})")
    return torch.device(name)


def cpu_has_bf16() -> bool:
    """Whether this CPU runs bf16 natively (oneDNN's AMX or AVX512-BF16 path)."""
    try:
        return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(name: str, device: torch.device) -> str:
    """"auto" → bf16 where the device runs it natively, else fp32; fp16 on CPU → ConfigError."""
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
