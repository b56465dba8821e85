"""Fused DCNv2: the C++ "bilinear-sample K taps × modulate" columns, then one GEMM with the weight."""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from ninet.models.kernels.loader import require


def accumulation_dtype(x: torch.Tensor) -> torch.dtype:
    """float64 for float64 inputs, float32 otherwise: the dtype of offsets, masks and gradients."""
    return torch.float64 if x.dtype == torch.float64 else torch.float32


def columns_dtype(x: torch.Tensor) -> torch.dtype:
    """The dtype the weight GEMM reads: the autocast dtype under CPU autocast, else float32 (float64 stays)."""
    if x.dtype == torch.float64:
        return torch.float64
    return torch.get_autocast_dtype("cpu") if torch.is_autocast_enabled("cpu") else torch.float32


class DeformColumns(torch.autograd.Function):
    """(B, H, W, C) channels-last x, (B, 2K, H, W) offsets, (B, K, H, W) masks → (B, H·W, K·C) columns."""

    @staticmethod
    def forward(ctx, x, offset, mask, kh: int, kw: int, dilation: int, dtype: torch.dtype):
        ctx.save_for_backward(x, offset, mask)
        ctx.kernel = (kh, kw, dilation)
        return require().deform_columns(x, offset, mask, kh, kw, dilation, dtype)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_columns):
        x, offset, mask = ctx.saved_tensors
        grad_x, grad_offset, grad_mask = require().deform_columns_backward(
            grad_columns.contiguous(), x, offset, mask, *ctx.kernel
        )
        return grad_x.to(x.dtype), grad_offset, grad_mask, None, None, None, None


def deform_columns(
    x: torch.Tensor, offset: torch.Tensor, mask: torch.Tensor, kh: int, kw: int, dilation: int = 1
) -> torch.Tensor:
    """columns[b, p, k, c] = m_k(p) · x(p + p_k + Δp_k(p))[c]: bilinear, zeros outside, align_corners=True.

    Args:
        x: (B, C, H, W) float32, bfloat16 or float64, any memory format (read channels-last).
        offset: (B, 2K, H, W) (Δy, Δx) pixels per tap, taps row-major over the kh × kw window.
        mask: (B, K, H, W) modulation m_k.

    Returns:
        (B, H·W, K·C) in :func:`columns_dtype` (bf16 under CPU autocast), k-major: index k·C + c.
    """
    acc = accumulation_dtype(x)
    x_cl = x.permute(0, 2, 3, 1).contiguous()  # free for a channels_last x
    offset, mask = offset.to(acc).contiguous(), mask.to(acc).contiguous()
    return DeformColumns.apply(x_cl, offset, mask, kh, kw, dilation, columns_dtype(x))


def deform_conv2d(
    x: torch.Tensor,
    offset: torch.Tensor,
    mask: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None = None,
    dilation: int = 1,
) -> torch.Tensor:
    """The fused equal of :func:`ninet.models.deform_conv.deform_conv2d` (same arguments, shapes and result).

    Args:
        x: (B, C, H, W). offset: (B, 2K, H, W) pixels. mask: (B, K, H, W).
        weight: (O, C, kh, kw). bias: (O,) or None.

    Returns:
        (B, O, H, W), in x's memory format.
    """
    out_ch, c, kh, kw = weight.shape
    b, _, h, w = x.shape
    columns = deform_columns(x, offset, mask, kh, kw, dilation)  # (B, H·W, K·C)
    taps_weight = weight.permute(0, 2, 3, 1).reshape(out_ch, kh * kw * c)  # (O, K·C), k-major like the columns
    y = torch.matmul(columns, taps_weight.t()).view(b, h, w, out_ch).permute(0, 3, 1, 2)  # bf16 GEMM under autocast
    y = y if bias is None else y + bias.view(1, -1, 1, 1)
    return y if x.is_contiguous(memory_format=torch.channels_last) else y.contiguous()
