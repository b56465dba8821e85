"""Residual refinement at s = 2, 1, 0: plain, or affinity-aware (ARL, §9) with Eq. 7 and Eq. 8 switched on."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.attention import ErrorAttention
from ninet.models.blocks import concat, scaled
from ninet.models.deform_conv import DeformConv2d
from ninet.models.dynamic_filter import DynamicLocalFilter
from ninet.models.warp import full_precision_forward


def _act() -> nn.Module:
    return nn.LeakyReLU(0.1, inplace=True)


class DeformableHourglass(nn.Module):
    """3×3 s2 → 64, DCNv2 64 → 64, 3×3 s2 → 128, DCNv2 128 → 128, two up stages with 1×1 skips, 1×1 → 1 (§9c).

    The output layer is zero-initialised so a fresh residual stage leaves the disparity unchanged.
    Input H and W must be divisible by 4.
    """

    def __init__(self, in_ch: int, width: float):
        super().__init__()
        c64, c128, c32 = scaled(64, width), scaled(128, width), scaled(32, width)
        self.down1 = nn.Sequential(nn.Conv2d(in_ch, c64, 3, 2, 1), _act())
        self.deform1 = nn.Sequential(DeformConv2d(c64, c64), _act())
        self.down2 = nn.Sequential(nn.Conv2d(c64, c128, 3, 2, 1), _act())
        self.deform2 = nn.Sequential(DeformConv2d(c128, c128), _act())
        self.up2 = nn.Sequential(nn.ConvTranspose2d(c128, c64, 4, 2, 1), _act())
        self.skip1 = nn.Conv2d(c64, c64, 1)
        self.up1 = nn.Sequential(nn.ConvTranspose2d(c64, c32, 4, 2, 1), _act())
        self.skip0 = nn.Conv2d(in_ch, c32, 1)
        self.out = nn.Conv2d(c32, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, in_ch, H, W) → residual (B, 1, H, W) in the pixels of this scale."""
        x1 = self.deform1(self.down1(x))
        x2 = self.deform2(self.down2(x1))
        y1 = self.up2(x2) + self.skip1(x1)
        y0 = self.up1(y1) + self.skip0(x)
        return full_precision_forward(self.out, y0)  # a residual disparity: float32


class ResidualStage(nn.Module):
    """Residual_s(Q, F_s) with X = [Q, F_s]: optional attention (Eq. 7), optional dynamic filter (Eq. 8), hourglass.

    Args:
        query_ch: channels of Q = [I_l, I_r, d/2^s, E_s (, n_s)].
        feature_ch: channels of the decoder features F_s.
        width: channel multiplier.
        attention, dynamic_filtering: Table 1's flags. kernel: k of Eq. 8.
    """

    def __init__(self, query_ch: int, feature_ch: int, width: float, attention: bool, dynamic_filtering: bool, kernel: int = 3):
        super().__init__()
        x_ch = query_ch + feature_ch
        hidden = scaled(32, width)
        self.attention = ErrorAttention(query_ch, x_ch, hidden) if attention else None
        self.filter = DynamicLocalFilter(query_ch, hidden, kernel) if dynamic_filtering else None
        self.hourglass = DeformableHourglass(x_ch, width)

    def forward(self, query: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Residual (B, 1, H_s, W_s) in scale-s pixels (the caller multiplies by 2^s)."""
        x = concat([query, features])
        if self.attention is not None:
            x = self.attention(query, x)  # Eq. 7
        if self.filter is not None:
            x = self.filter(query, x)  # Eq. 8
        return self.hourglass(x)
