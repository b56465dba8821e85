"""1-D correlation cost volume (Eq. 1, §2)."""

from __future__ import annotations

import torch
from torch import nn

from ninet.shapes import check_shapes


def correlation_1d(left: torch.Tensor, right: torch.Tensor, levels: int) -> torch.Tensor:
    """Horizontal correlation: ``Corr(d, x, y) = mean_c f_l(x, y) · f_r(x − d, y)`` for x ≥ d, else 0 (Eq. 1).

    The paper's Eq. 1 swaps the l and r indices; this is the DispNetC/FADNet form.

    Args:
        left: (B, C, H, W) left features.
        right: (B, C, H, W) right features.
        levels: number of disparities D (0 … D−1, in the features' pixels).

    Returns:
        (B, D, H, W) cost volume.
    """
    dims = check_shapes(left=(left, "B C H W"), right=(right, "B C H W"))
    width = dims["W"]
    # Right features padded with D−1 zeros on the left: padded[..., x + D − 1 − d] = f_r(x − d).
    padded = nn.functional.pad(right, (levels - 1, 0))
    windows = padded.unfold(3, width, 1)  # (B, C, H, D, W) view: windows[:, :, :, k] = padded[..., k:k+W]
    windows = windows.flip(3)  # index d now reads f_r(x − d)
    return torch.einsum("bchw,bchdw->bdhw", left, windows) / left.shape[1]


class Correlation(nn.Module):
    """``correlation_1d`` over ``levels`` disparities, as a module."""

    def __init__(self, levels: int):
        super().__init__()
        self.levels = levels

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return correlation_1d(left, right, self.levels)
