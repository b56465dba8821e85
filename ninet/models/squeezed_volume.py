"""EDNet's squeezed 3-D concatenation volume, an option of the authors' code (§2; off by default)."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import scaled
from ninet.models.correlation import shifted_right


class SqueezedVolume(nn.Module):
    """Concatenate squeezed left/right features at every disparity, three 3×3×3 Conv3d → (B, D, H, W).

    Args:
        in_ch: channels of the 1/8 features.
        levels: disparities D at 1/8 scale.
        width: channel multiplier.

    Attributes:
        export: build the volume the ONNX-traceable way (set by :meth:`ninet.models.ninet.NINet.for_export`).
    """

    def __init__(self, in_ch: int, levels: int, width: float = 1.0):
        super().__init__()
        squeeze = scaled(16, width, minimum=4)
        hidden = scaled(32, width)
        self.levels = levels
        self.export = False
        self.squeeze = nn.Conv2d(in_ch, squeeze, 1)
        self.aggregate = nn.Sequential(
            nn.Conv3d(2 * squeeze, hidden, 3, 1, 1),
            nn.LeakyReLU(0.1, inplace=True),
            nn.Conv3d(hidden, hidden, 3, 1, 1),
            nn.LeakyReLU(0.1, inplace=True),
            nn.Conv3d(hidden, 1, 3, 1, 1),
        )

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``left``, ``right`` (B, C, H, W) → (B, D, H, W) volume channels."""
        fl, fr = self.squeeze(left), self.squeeze(right)
        shifted = shifted_right(fr, self.levels, export=self.export)  # (B, c, D, H, W): f_r(x − d)
        volume = torch.cat([fl.unsqueeze(2).expand(-1, -1, self.levels, -1, -1), shifted], dim=1)
        return self.aggregate(volume)[:, 0]
