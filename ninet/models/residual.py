"""Residual refinement at s = 2, 1, 0: plain, or affinity-aware (ARL, §9): Eq. 7, Eq. 8 and the deformable hourglass."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.attention import ErrorAttention
from ninet.models.blocks import concat, scaled
from ninet.models.deform_conv import DeformConv2d
from ninet.models.dynamic_filter import DynamicLocalFilter
from ninet.models.warp import full_precision, full_precision_forward


def residual_update(disparity: torch.Tensor, residual: torch.Tensor, scale: int) -> torch.Tensor:
    """d_s = ReLU(d + 2^s · R_s) (§4 step 4): a residual in scale-s pixels added to a full-resolution disparity.

    Args:
        disparity: (B, 1, H_s, W_s) d, full-resolution pixels.
        residual: (B, 1, H_s, W_s) R_s, pixels of scale s (1/2^s resolution); taken in float32.
        scale: s.

    Returns:
        (B, 1, H_s, W_s) d_s ≥ 0, full-resolution pixels.
    """
    return torch.relu(disparity + 2**scale * full_precision(residual))


def _act() -> nn.Module:
    return nn.LeakyReLU(0.1, inplace=True)


class ResidualHourglass(nn.Module):
    """3×3 s2 → 64, M 64 → 64, 3×3 s2 → 128, M 128 → 128, two up stages with 1×1 skips, 1×1 → 1 (§9c).

    M is a DCNv2 layer (``deformable``, ARL's hourglass [P]) or a plain 3×3 conv (the authors'
    ``res_submodule``, the rows of Table 1 without ARL). The middle layers are named ``deform1``,
    ``deform2`` or ``conv1``, ``conv2`` after what they are. The output layer is zero-initialised so
    a fresh residual stage leaves the disparity unchanged. Input H and W must be divisible by 4.
    """

    def __init__(self, in_ch: int, width: float, deformable: bool = True):
        super().__init__()
        c64, c128, c32 = scaled(64, width), scaled(128, width), scaled(32, width)
        middle = DeformConv2d if deformable else (lambda i, o: nn.Conv2d(i, o, 3, 1, 1))
        self.middle = ("deform1", "deform2") if deformable else ("conv1", "conv2")
        self.down1 = nn.Sequential(nn.Conv2d(in_ch, c64, 3, 2, 1), _act())
        self.add_module(self.middle[0], nn.Sequential(middle(c64, c64), _act()))
        self.down2 = nn.Sequential(nn.Conv2d(c64, c128, 3, 2, 1), _act())
        self.add_module(self.middle[1], nn.Sequential(middle(c128, c128), _act()))
        self.up2 = nn.Sequential(nn.ConvTranspose2d(c128, c64, 4, 2, 1), _act())
        self.skip1 = nn.Conv2d(c64, c64, 1)
        self.up1 = nn.Sequential(nn.ConvTranspose2d(c64, c32, 4, 2, 1), _act())
        self.skip0 = nn.Conv2d(in_ch, c32, 1)
        self.out = nn.Conv2d(c32, 1, 1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, in_ch, H, W) → residual (B, 1, H, W) in the pixels of this scale."""
        middle1, middle2 = (getattr(self, name) for name in self.middle)
        x1 = middle1(self.down1(x))
        x2 = middle2(self.down2(x1))
        y1 = self.up2(x2) + self.skip1(x1)
        y0 = self.up1(y1) + self.skip0(x)
        return full_precision_forward(self.out, y0)  # a residual disparity: float32


class ResidualStage(nn.Module):
    """Residual_s(Q, F_s) with X = [Q, F_s (, C_s)]: optional attention (Eq. 7), optional dynamic filter (Eq. 8), hourglass.

    Args:
        query_ch: channels of Q = [I_l, I_r, d/2^s, E_s (, n_s)].
        feature_ch: channels of the decoder features F_s.
        width: channel multiplier.
        attention, dynamic_filtering: Table 1's flags. kernel: k of Eq. 8.
        spatial_attention: one Eq. 7 map for all channels (else one per channel).
        deformable: DCNv2 layers in the hourglass (else plain 3×3 convs).
        cost_ch: channels of the local cost window C_s appended to X (:mod:`ninet.models.local_cost`; 0: none).
    """

    def __init__(
        self,
        query_ch: int,
        feature_ch: int,
        width: float,
        attention: bool,
        dynamic_filtering: bool,
        kernel: int = 3,
        spatial_attention: bool = True,
        deformable: bool = True,
        cost_ch: int = 0,
    ):
        super().__init__()
        x_ch = query_ch + feature_ch + cost_ch
        hidden = scaled(32, width)
        self.attention = ErrorAttention(query_ch, x_ch, hidden, spatial_attention) if attention else None
        self.filter = DynamicLocalFilter(query_ch, hidden, kernel) if dynamic_filtering else None
        self.hourglass = ResidualHourglass(x_ch, width, deformable)

    def forward(self, query: torch.Tensor, features: torch.Tensor, cost: torch.Tensor | None = None) -> torch.Tensor:
        """Residual R_s (B, 1, H_s, W_s) in scale-s pixels, for :func:`residual_update`; ``cost`` C_s is
        given exactly when the stage was built with ``cost_ch``."""
        x = concat([query, features, *([cost] if cost is not None else [])])
        if self.attention is not None:
            x = self.attention(query, x)  # Eq. 7
        if self.filter is not None:
            x = self.filter(query, x)  # Eq. 8
        return self.hourglass(x)
