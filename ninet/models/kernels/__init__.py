"""Fused CPU kernels (a C++ extension) for the sampling stages: DCNv2 columns, NDP propagation, the warp, the cost
window; and the band match's SGM paths (inference only, no backward).

Each op is a ``torch.autograd.Function`` with a C++ forward and backward, equal to the reference
PyTorch functions of :mod:`ninet.models.deform_conv`, :mod:`ninet.models.propagation` and
:mod:`ninet.models.warp` and :mod:`ninet.models.local_cost` up to rounding. Those stay the reference, the fallback (no compiler, a failed
build, ``NINET_KERNELS=0``) and the path traced for ONNX export: :func:`use_fused` decides per call.
"""

from __future__ import annotations

import torch

from ninet.models.kernels.band import band_aggregate
from ninet.models.kernels.deform import deform_conv2d
from ninet.models.kernels.loader import available, enabled, extension, reason
from ninet.models.kernels.propagate import propagate
from ninet.models.kernels.warp import warp_right_to_left
from ninet.models.kernels.window import unit_correlation

__all__ = [
    "available", "band_aggregate", "deform_conv2d", "enabled", "extension", "propagate", "reason", "unit_correlation", "use_fused",
    "warp_right_to_left",
]

#: dtypes the kernels read (bf16 feature maps under autocast, float32 offsets and maps, float64 for gradcheck)
SUPPORTED_DTYPES = (torch.float32, torch.bfloat16, torch.float64)


def _tracing() -> bool:
    """Inside ``torch.jit`` tracing/scripting, an ONNX export or ``torch.compile``: use the reference ops."""
    return (
        torch.jit.is_tracing()
        or torch.jit.is_scripting()
        or torch.onnx.is_in_onnx_export()
        or torch.compiler.is_compiling()
    )


def use_fused(*tensors: torch.Tensor) -> bool:
    """Whether the fused kernels should run on ``tensors``: enabled and built, CPU tensors of supported
    dtypes, not traced for export or compiled. Builds the extension on the first call."""
    if not enabled() or _tracing():
        return False
    if any(t.device.type != "cpu" or t.dtype not in SUPPORTED_DTYPES for t in tensors):
        return False
    return available()
