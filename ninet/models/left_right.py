"""The left-right check of a disparity map: the right view's own match, and where the two agree.

A left pixel x with disparity d sees the right pixel x − d; the right view's match at x − d should
point back with the same disparity. Where it does not, the pixel is occluded in the right view or one of
the matches is wrong (Eq. B6 in :mod:`ninet.models.band_sgm`). The right view's match needs a prior in the
right view's pixels: the left disparity forward-warped there (:func:`forward_warp`).
"""

from __future__ import annotations

import torch

from ninet.models.fill import background_fill
from ninet.shapes import check_shapes


def _target_columns(disparity: torch.Tensor) -> torch.Tensor:
    """x − round(d) of every pixel of a (B, 1, H, W) disparity, as int64 (may fall outside the image)."""
    cols = torch.arange(disparity.shape[-1], device=disparity.device).expand(disparity.shape)
    return cols - disparity.round().long()


def forward_warp(disparity: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """A left-view disparity moved to the right view's pixels: d_R(x − round(d(x))) = d(x).

    Where several left pixels land on one right pixel the largest disparity wins (the nearest surface
    hides the others); right pixels no valid left pixel lands on take their row's background fill
    (:func:`ninet.models.fill.background_fill`).

    Args:
        disparity: (B, 1, H, W) float, left-view pixels.
        valid: (B, 1, H, W) bool, the pixels to move (their values finite and ≥ 0).

    Returns:
        (B, 1, H, W), the right view's disparity, pixels.
    """
    check_shapes(check_shapes(disparity=(disparity, "B 1 H W")), valid=(valid, "B 1 H W"))
    b, _, h, w = disparity.shape
    target = _target_columns(torch.where(valid, disparity, torch.zeros_like(disparity)))
    moved = valid & (target >= 0) & (target < w)
    rows = torch.arange(b * h, device=disparity.device).view(b, 1, h, 1).expand(disparity.shape)
    index = (rows * w + target.clamp(0, w - 1))[moved]
    out = torch.full((b * h * w,), -1.0, dtype=disparity.dtype, device=disparity.device)
    out.scatter_reduce_(0, index, disparity[moved], reduce="amax")
    out = out.view(b, 1, h, w)
    return background_fill(out, out >= 0)


def left_right_consistent(disparity: torch.Tensor, right_disparity: torch.Tensor, threshold: float) -> torch.Tensor:
    """Where |d(x) − d_R(x − round(d(x)))| ≤ threshold (px); a match outside the right view compares with its border.

    Args:
        disparity: (B, 1, H, W) the left view's disparity, pixels.
        right_disparity: (B, 1, H, W) the right view's, pixels.
        threshold: the largest disagreement kept, pixels.

    Returns:
        (B, 1, H, W) bool; False where either value is not finite.

    Example:
        >>> d = torch.tensor([[[[0.0, 1.0, 1.0, 3.0]]]])
        >>> left_right_consistent(d, torch.tensor([[[[1.0, 1.0, 2.0, 0.0]]]]), 0.5)[0, 0, 0].tolist()
        [False, True, True, False]
    """
    check_shapes(check_shapes(disparity=(disparity, "B 1 H W")), right_disparity=(right_disparity, "B 1 H W"))
    finite = torch.isfinite(disparity)
    columns = _target_columns(torch.where(finite, disparity, torch.zeros_like(disparity))).clamp(0, disparity.shape[-1] - 1)
    back = right_disparity.gather(-1, columns)
    return finite & torch.isfinite(back) & ((disparity - back).abs() <= threshold)
