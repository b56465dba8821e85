"""Small building blocks shared by every stage: channel scaling, conv layers and the residual block (§1)."""

from __future__ import annotations

import torch
from torch import nn


def scaled(channels: int, multiplier: float, minimum: int = 8) -> int:
    """Channel count ``channels`` of the paper's network at width ``multiplier``, rounded to a multiple of 4."""
    return max(minimum, int(round(channels * multiplier / 4.0)) * 4)


def conv(in_ch: int, out_ch: int, kernel: int = 3, stride: int = 1, leaky: bool = True) -> nn.Sequential:
    """Conv → LeakyReLU(0.1) (or ReLU), 'same' padding, as DispNetC's layers [F]."""
    return nn.Sequential(
        nn.Conv2d(in_ch, out_ch, kernel, stride, padding=kernel // 2, bias=True),
        nn.LeakyReLU(0.1, inplace=True) if leaky else nn.ReLU(inplace=True),
    )


def upconv(in_ch: int, out_ch: int) -> nn.Sequential:
    """ConvTranspose 4×4 stride 2 → LeakyReLU(0.1): exact ×2 upsampling (§3)."""
    return nn.Sequential(nn.ConvTranspose2d(in_ch, out_ch, 4, 2, 1, bias=True), nn.LeakyReLU(0.1, inplace=True))


class ResBlock(nn.Module):
    """conv3×3 → BN → ReLU → conv3×3 → BN, plus shortcut (1×1 conv + BN when shape changes), ReLU (§1)."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm2d(out_ch))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.shortcut(x))


def concat(tensors: list[torch.Tensor] | tuple[torch.Tensor, ...], dim: int = 1) -> torch.Tensor:
    """``torch.cat`` in the autocast compute dtype while autocast is on (bf16/fp16), else as ``torch.cat``.

    A float32 image or disparity concatenated with bf16 features would promote the whole map to
    float32, and every following layer would pay a cast and twice the memory traffic.
    """
    device = tensors[0].device.type
    if not torch.is_autocast_enabled(device):
        return torch.cat(list(tensors), dim)
    dtype = torch.get_autocast_dtype(device)
    return torch.cat([t.to(dtype) for t in tensors], dim)


def downsample_image(image: torch.Tensor, scale: int) -> torch.Tensor:
    """Average-pool ``image`` (B, C, H, W) by 2^scale (§0)."""
    return image if scale == 0 else nn.functional.avg_pool2d(image, 2**scale)


def scale_pixels(disparity: torch.Tensor, scale: int) -> torch.Tensor:
    """A disparity in full-resolution pixels → pixels of scale s, d / 2^s (§0); any shape."""
    return disparity / 2**scale


def upsample2(x: torch.Tensor) -> torch.Tensor:
    """Bilinear ×2 upsampling, no value scaling (disparity stays in full-resolution pixels, §0)."""
    return nn.functional.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
