"""Fused right-to-left warp: bilinear along x by disparity, border padding, in C++."""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from ninet.models.kernels.loader import require


class Warp(torch.autograd.Function):
    """right (B, C, H, W), disparity (B, 1, H, W) → (B, C, H, W)."""

    @staticmethod
    def forward(ctx, right, disparity):
        ctx.save_for_backward(right, disparity)
        return require().warp(right, disparity)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        right, disparity = ctx.saved_tensors
        grad_right, grad_disparity = require().warp_backward(grad.contiguous(), right, disparity)
        return grad_right.to(right.dtype), grad_disparity


def warp_right_to_left(right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """Sample ``right`` at (x − d, y): bilinear, border padding; the fused :func:`ninet.models.warp.warp_right_to_left`.

    Args:
        right: (B, C, H, W) float32, bfloat16 or float64 image or features, any memory format.
        disparity: (B, 1, H, W) disparity in the pixels of this resolution.

    Returns:
        (B, C, H, W) contiguous, float64 for a float64 ``right``, else float32.
    """
    dtype = torch.float64 if right.dtype == torch.float64 else torch.float32
    return Warp.apply(right, disparity.to(dtype).contiguous())
