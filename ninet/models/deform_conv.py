"""Modulated deformable convolution (DCNv2) in pure PyTorch, on ``grid_sample`` (§9c).

torchvision's ``deform_conv2d`` is not usable beside this torch build, so the sampling is one
``grid_sample`` over a (B, K·H, W, 2) grid followed by an einsum with the weight in ``nn.Conv2d`` layout.
"""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.kernels import deform_conv2d as fused_deform_conv2d
from ninet.models.kernels import use_fused
from ninet.models.warp import full_precision, normalise_grid, pixel_grid
from ninet.shapes import check_shapes


def deform_conv2d(
    x: torch.Tensor,
    offset: torch.Tensor,
    mask: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor | None = None,
    dilation: int = 1,
) -> torch.Tensor:
    """y(p) = Σ_k w_k · m_k(p) · x(p + p_k + Δp_k(p)) + b, stride 1, 'same' padding, zeros outside.

    Args:
        x: (B, C, H, W) input.
        offset: (B, 2K, H, W) (Δy, Δx) pixels for each of the K = kh·kw kernel taps, row-major.
        mask: (B, K, H, W) modulation m_k.
        weight: (O, C, kh, kw), as ``nn.Conv2d.weight``.
        bias: (O,) or None.

    Returns:
        (B, O, H, W).
    """
    out_ch, _, kh, kw = weight.shape
    taps = kh * kw
    dims = check_shapes(x=(x, "B C H W"), weight=(weight, "O C * *"), mask=(mask, f"B {taps} H W"))
    check_shapes(dims=dims, offset=(offset, f"B {2 * taps} H W"))
    if use_fused(x, offset, mask, weight):  # the C++ kernel (ninet.models.kernels): same values, ≈3× faster
        return fused_deform_conv2d(x, offset, mask, weight, bias, dilation)
    b, c, h, w = x.shape
    offset = full_precision(offset)  # sampling positions in float32 whatever the autocast dtype
    ky, kx = torch.meshgrid(
        (torch.arange(kh, dtype=offset.dtype, device=x.device) - kh // 2) * dilation,
        (torch.arange(kw, dtype=offset.dtype, device=x.device) - kw // 2) * dilation,
        indexing="ij",
    )
    ys, xs = pixel_grid(h, w, offset)
    offset = offset.view(b, taps, 2, h, w)
    sample_y = ys + ky.reshape(1, taps, 1, 1) + offset[:, :, 0]  # (B, K, H, W)
    sample_x = xs + kx.reshape(1, taps, 1, 1) + offset[:, :, 1]
    grid = normalise_grid(sample_y, sample_x, h, w).reshape(b, taps * h, w, 2)
    source = full_precision(x)  # sampled in float32: one cast of the input, not of the K-times larger columns
    columns = nn.functional.grid_sample(source, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    columns = columns.view(b, c, taps, h, w).mul_(full_precision(mask).unsqueeze(1))  # in place: no second buffer
    y = torch.einsum("bckhw,ock->bohw", columns, weight.reshape(out_ch, c, taps))  # bf16 GEMM under autocast
    return y if bias is None else y + bias.view(1, -1, 1, 1)


class DeformConv2d(nn.Module):
    """DCNv2 layer: a zero-initialised conv predicts offsets and masks from the input itself.

    Masks are 2·sigmoid(m) [R], so at initialisation (zero offsets, unit masks) the layer equals
    the plain 3×3 convolution with the same weights.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel: int = 3):
        super().__init__()
        self.conv = nn.Conv2d(in_ch, out_ch, kernel, 1, kernel // 2)  # holds weight and bias
        self.taps = kernel * kernel
        self.offset_mask = nn.Conv2d(in_ch, 3 * self.taps, kernel, 1, kernel // 2)
        nn.init.zeros_(self.offset_mask.weight)
        nn.init.zeros_(self.offset_mask.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, in_ch, H, W) → (B, out_ch, H, W)."""
        om = full_precision(self.offset_mask(x)).contiguous()  # NCHW float32 offset and mask planes
        offset, mask = om[:, : 2 * self.taps], 2 * torch.sigmoid(om[:, 2 * self.taps :])
        return deform_conv2d(x, offset, mask, self.conv.weight, self.conv.bias)
