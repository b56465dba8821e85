"""Siamese residual feature encoder (§1): 1/2, 1/4 and 1/8 features, shared by left and right."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ninet.models.blocks import ResBlock, scaled


@dataclass
class Features:
    """Encoder outputs for one image: ``conv1`` (B, C1, H/2, W/2), ``conv2`` (B, C2, H/4, W/4), ``conv3`` (B, C3, H/8, W/8)."""

    conv1: torch.Tensor
    conv2: torch.Tensor
    conv3: torch.Tensor


class FeatureEncoder(nn.Module):
    """conv1 7×7 s2 3→64 LeakyReLU · conv2 ResBlock(64,128,2) · conv3 ResBlock(128,256,2), widths × ``width``."""

    def __init__(self, width: float = 1.0):
        super().__init__()
        c1, c2, c3 = scaled(64, width), scaled(128, width), scaled(256, width)
        self.channels = (c1, c2, c3)
        self.conv1 = nn.Sequential(nn.Conv2d(3, c1, 7, 2, 3, bias=True), nn.LeakyReLU(0.1, inplace=True))
        self.conv2 = ResBlock(c1, c2, stride=2)
        self.conv3 = ResBlock(c2, c3, stride=2)

    def forward(self, image: torch.Tensor) -> Features:
        """``image`` (B, 3, H, W) normalised, H and W divisible by 8."""
        f1 = self.conv1(image)
        f2 = self.conv2(f1)
        return Features(f1, f2, self.conv3(f2))
