"""Fused NDP step: sample 8 neighbours at learned offsets and mix them with normalised affinities, in C++."""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from ninet.models.kernels.loader import require


class Propagate(torch.autograd.Function):
    """disparity, confidence (B, 1, H, W), affinity (B, 8, H, W), offsets (B, 8, 2, H, W), floor → (B, 1, H, W)."""

    @staticmethod
    def forward(ctx, disparity, confidence, affinity, offsets, floor: float):
        ctx.save_for_backward(disparity, confidence, affinity, offsets)
        ctx.floor = floor
        return require().propagate(disparity, confidence, affinity, offsets, floor)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        grads = require().propagate_backward(grad.contiguous(), *ctx.saved_tensors, ctx.floor)
        return (*grads, None)


def propagate(
    disparity: torch.Tensor, confidence: torch.Tensor, affinity: torch.Tensor, offsets: torch.Tensor, floor: float
) -> torch.Tensor:
    """d̃_p = d_p + Σ_i a_i c_i (d_i − d_p) / max(floor, Σ_j |a_j c_j|) (Eq. 5–6), d_i, c_i read at p + p_i + Δp_i.

    The fused equal of :func:`ninet.models.propagation.propagate` with learned offsets; neighbours are
    sampled bilinearly, zeros outside the image, align_corners=True.

    Args:
        disparity: (B, 1, H, W) pixels. confidence: (B, 1, H, W) in [0, 1]. affinity: (B, 8, H, W) a_i.
        offsets: (B, 8, 2, H, W) (Δy, Δx) pixels. floor: ε (``"paper"``) or 1 (``"nlspn"``).

    Returns:
        (B, 1, H, W) propagated disparity, pixels; float64 if any input is, else float32.
    """
    tensors = (disparity, confidence, affinity, offsets)
    dtype = torch.float64 if any(t.dtype == torch.float64 for t in tensors) else torch.float32
    return Propagate.apply(*(t.to(dtype).contiguous() for t in tensors), float(floor))
