"""Aggregation U-Net (DispNetC-Res, §3): cost volume → decoder features at 1/8, 1/4, 1/2 and 1/1."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import ResBlock, concat, conv, scaled, upconv


class AggregationUNet(nn.Module):
    """Encoder conv3_1 … conv6_1 (1/8 → 1/64), decoder upconv/iconv back to full resolution.

    Args:
        in_ch: channels of the volume (correlation + redirect [+ squeezed volume]).
        skip_ch: channels of the 1/4 and 1/2 encoder skips (conv2_l, conv1_l).
        width: channel multiplier.
    """

    def __init__(self, in_ch: int, skip_ch: tuple[int, int], width: float = 1.0):
        super().__init__()
        c = {n: scaled(n, width) for n in (32, 64, 128, 256, 512, 1024)}
        self.conv3_1 = ResBlock(in_ch, c[256])
        self.conv4 = ResBlock(c[256], c[512], 2)
        self.conv4_1 = ResBlock(c[512], c[512])
        self.conv5 = ResBlock(c[512], c[512], 2)
        self.conv5_1 = ResBlock(c[512], c[512])
        self.conv6 = ResBlock(c[512], c[1024], 2)
        self.conv6_1 = ResBlock(c[1024], c[1024])
        skip2, skip1 = skip_ch
        self.upconv5, self.iconv5 = upconv(c[1024], c[512]), conv(c[512] + c[512], c[512])
        self.upconv4, self.iconv4 = upconv(c[512], c[256]), conv(c[256] + c[512], c[256])
        self.upconv3, self.iconv3 = upconv(c[256], c[128]), conv(c[128] + c[256], c[128])
        self.upconv2, self.iconv2 = upconv(c[128], c[64]), conv(c[64] + skip2, c[64])
        self.upconv1, self.iconv1 = upconv(c[64], c[32]), conv(c[32] + skip1, c[32])
        self.upconv0, self.iconv0 = upconv(c[32], c[32]), conv(c[32] + 3, c[32])
        #: channels of the decoder features F_3, F_2, F_1, F_0
        self.feature_channels = (c[128], c[64], c[32], c[32])

    def forward(
        self, volume: torch.Tensor, skip2: torch.Tensor, skip1: torch.Tensor, image: torch.Tensor
    ) -> list[torch.Tensor]:
        """Decoder features ``[F_3, F_2, F_1, F_0]`` at 1/8, 1/4, 1/2, 1.

        Args:
            volume: (B, in_ch, H/8, W/8). skip2: (B, ·, H/4, W/4). skip1: (B, ·, H/2, W/2).
            image: (B, 3, H, W) the normalised left image (the full-resolution skip).
        """
        x3 = self.conv3_1(volume)
        x4 = self.conv4_1(self.conv4(x3))
        x5 = self.conv5_1(self.conv5(x4))
        x6 = self.conv6_1(self.conv6(x5))
        i5 = self.iconv5(torch.cat([self.upconv5(x6), x5], 1))
        i4 = self.iconv4(torch.cat([self.upconv4(i5), x4], 1))
        i3 = self.iconv3(torch.cat([self.upconv3(i4), x3], 1))
        i2 = self.iconv2(torch.cat([self.upconv2(i3), skip2], 1))
        i1 = self.iconv1(torch.cat([self.upconv1(i2), skip1], 1))
        i0 = self.iconv0(concat([self.upconv0(i1), image]))
        return [i3, i2, i1, i0]


class DisparityHead(nn.Module):
    """1/8 head: d3 = ReLU(conv3×3(iconv3 → 1)), full-resolution pixels (§3)."""

    def __init__(self, in_ch: int):
        super().__init__()
        self.conv = nn.Conv2d(in_ch, 1, 3, 1, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.conv(features))
