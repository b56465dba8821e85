"""Two-level encoder–decoder used by the confidence head (§6) and the normal refinement (§5)."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import conv, upconv


class Hourglass(nn.Module):
    """conv → two stride-2 levels → two transposed-conv levels with additive skips → 3×3 conv to ``out_ch``.

    Input H and W must be divisible by 4.
    """

    def __init__(self, in_ch: int, width: int, out_ch: int):
        super().__init__()
        self.stem = conv(in_ch, width)
        self.down1 = conv(width, 2 * width, stride=2)
        self.down2 = conv(2 * width, 2 * width, stride=2)
        self.up2 = upconv(2 * width, 2 * width)
        self.up1 = upconv(2 * width, width)
        self.head = nn.Conv2d(width, out_ch, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x0 = self.stem(x)
        x1 = self.down1(x0)
        x2 = self.down2(x1)
        y1 = self.up2(x2) + x1
        return self.head(self.up1(y1) + x0)
