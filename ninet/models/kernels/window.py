"""The fused local cost window: the K dot products of the left features with the warped right ones, in C++."""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from ninet.models.kernels.loader import require


class Window(torch.autograd.Function):
    """left, right (B, C, H, W), disparity (B, 1, H, W) → (B, 2r + 1, H, W); no gradient for the disparity."""

    @staticmethod
    def forward(ctx, left, right, disparity, radius):
        ctx.save_for_backward(left, right, disparity)
        ctx.radius = radius
        return require().window(left, right, disparity, radius)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        left, right, disparity = ctx.saved_tensors
        grad_left, grad_right = require().window_backward(grad.contiguous(), left, right, disparity, ctx.radius)
        return grad_left, grad_right, None, None


def unit_correlation(left_unit: torch.Tensor, right_unit: torch.Tensor, disparity: torch.Tensor, radius: int) -> torch.Tensor:
    """The fused :func:`ninet.models.local_cost.unit_correlation`: C(k) = ⟨f̂_l(x), f̂_r(x − d − k)⟩, k = −r … r.

    Args:
        left_unit, right_unit: (B, C, H, W) float32 or float64 features (at unit length there).
        disparity: (B, 1, H, W) in the pixels of this resolution; not differentiated through.
        radius: r.

    Returns:
        (B, 2r + 1, H, W) in the features' dtype.
    """
    dtype = left_unit.dtype
    return Window.apply(left_unit.contiguous(), right_unit.to(dtype).contiguous(),
                        disparity.detach().to(dtype).contiguous(), radius)  # fmt: skip
