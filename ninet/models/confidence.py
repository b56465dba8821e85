"""Confidence head (§6): how far to trust the current disparity, trained with the HITNet loss."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import concat, scale_pixels, scaled
from ninet.models.hourglass import Hourglass


class ConfidenceHead(nn.Module):
    """c_s = sigmoid(hourglass([d / 2^s, E_s, F_s])): (B, 1, H_s, W_s) in (0, 1).

    Args:
        feature_ch: channels of the decoder features F_s.
        width: channel multiplier (hourglass width 32 at full width).
    """

    def __init__(self, feature_ch: int, width: float):
        super().__init__()
        self.net = Hourglass(1 + 3 + feature_ch, scaled(32, width), 1)

    def forward(self, disparity: torch.Tensor, error: torch.Tensor, features: torch.Tensor, scale: int) -> torch.Tensor:
        """``disparity`` (B, 1, H_s, W_s) full-resolution pixels; ``error`` E_s (B, 3, ·); ``features`` F_s."""
        return torch.sigmoid(self.net(concat([scale_pixels(disparity, scale), error, features])))
