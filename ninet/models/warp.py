"""Image warping by disparity and the signed warped error E_s (§0)."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import scale_pixels
from ninet.models.kernels import use_fused
from ninet.models.kernels import warp_right_to_left as fused_warp_right_to_left
from ninet.shapes import check_shapes


def full_precision(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is bf16/fp16 (autocast), else unchanged (float64 stays float64)."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


def full_precision_forward(module: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """``module(x)`` in float32 with autocast off.

    For the few small layers whose outputs are disparities, disparity residuals or sampling offsets:
    a bf16 output carries only 8 significant bits (a 100 px disparity would be off by up to 0.4 px).
    """
    with torch.autocast(x.device.type, enabled=False):
        return module(full_precision(x))


def pixel_grid(height: int, width: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel coordinates ``(ys, xs)``, each (1, H, W), dtype and device of ``like``."""
    ys = torch.arange(height, dtype=like.dtype, device=like.device).view(1, height, 1).expand(1, height, width)
    xs = torch.arange(width, dtype=like.dtype, device=like.device).view(1, 1, width).expand(1, height, width)
    return ys, xs


#: normalised coordinates are clamped to ±GRID_LIMIT: at least one pixel beyond the image, where
#: zero padding samples 0 and border padding the border, exactly as the unclamped position would
GRID_LIMIT = 3.0


def normalise_grid(ys: torch.Tensor, xs: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates → ``grid_sample``'s [−1, 1] (align_corners=True, the one convention used throughout).

    Every sampler (warping, deformable convolution, propagation) passes through here, so a
    non-finite or huge position (a diverging offset head, a NaN disparity) cannot reach
    ``grid_sample``: ±inf and huge values are clamped to :data:`GRID_LIMIT` (still outside the
    image, same result), NaN becomes a position outside the image (samples 0 with zero padding).
    The output is finite whenever the sampled maps are.
    """
    gx = xs * (2.0 / max(width - 1, 1)) - 1.0
    gy = ys * (2.0 / max(height - 1, 1)) - 1.0
    grid = torch.stack((gx, gy), dim=-1)
    return torch.where(torch.isnan(grid), GRID_LIMIT, grid.clamp(-GRID_LIMIT, GRID_LIMIT))


def warp_right_to_left(right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """Sample ``right`` at (x − d, y): bilinear, border padding.

    Args:
        right: (B, C, H, W) image or features.
        disparity: (B, 1, H, W) disparity in the pixels of this resolution.

    Returns:
        (B, C, H, W) right image warped into the left view.
    """
    dims = check_shapes(right=(right, "B C H W"), disparity=(disparity, "B 1 H W"))
    if use_fused(right, disparity):  # the C++ kernel (ninet.models.kernels): same values
        return fused_warp_right_to_left(right, disparity)
    h, w = dims["H"], dims["W"]
    disparity = full_precision(disparity)
    ys, xs = pixel_grid(h, w, disparity)
    grid = normalise_grid(ys.expand_as(disparity[:, 0]), xs - disparity[:, 0], h, w)
    # sampled in float32 whatever the autocast dtype: a reduced-precision grid misplaces pixels
    return nn.functional.grid_sample(
        full_precision(right),
        grid.to(full_precision(right).dtype),
        mode="bilinear",
        padding_mode="border",
        align_corners=True,
    )


def warped_error(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor, scale: int) -> torch.Tensor:
    """E_s = warp(right, d / 2^s) − left, signed, 3 channels (§0).

    Args:
        left, right: (B, 3, H_s, W_s) images at scale s.
        disparity: (B, 1, H_s, W_s) in full-resolution pixels.
        scale: s, the image is 1/2^s of full resolution.
    """
    return warp_right_to_left(right, scale_pixels(disparity, scale)) - left
