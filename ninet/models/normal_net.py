"""Surface-normal sub-net (§5, paper §3.2 and appendix A): coarse-to-fine unit normals at 1/8 … 1."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.aggregation import AggregationUNet
from ninet.models.blocks import concat, scaled, upsample2
from ninet.models.hourglass import Hourglass
from ninet.models.warp import full_precision


def unit(normals: torch.Tensor) -> torch.Tensor:
    """L2-normalise (B, 3, H, W) over the 3 channels."""
    return nn.functional.normalize(full_precision(normals), dim=1, eps=1e-6)


class NormalRefinement(nn.Module):
    """R_s: a shallow U-Net on [I_l, I_r, up2(n_{s+1}), F_s] predicting a residual normal (§5)."""

    def __init__(self, feature_ch: int, width: float):
        super().__init__()
        self.net = Hourglass(3 + 3 + 3 + feature_ch, scaled(32, width), 3)

    def forward(self, left: torch.Tensor, right: torch.Tensor, coarse: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        return self.net(concat([left, right, coarse, features]))


class NormalSubNet(nn.Module):
    """DispNetC-style normal network on the shared volume: its own U-Net, n3 head, refinements at s = 2, 1, 0.

    Args:
        volume_ch: channels of the 1/8 volume it reads.
        skip_ch: channels of the 1/4, 1/2 encoder skips.
        width: channel multiplier.
    """

    def __init__(self, volume_ch: int, skip_ch: tuple[int, int], width: float):
        super().__init__()
        self.unet = AggregationUNet(volume_ch, skip_ch, width)
        f3, f2, f1, f0 = self.unet.feature_channels
        self.head = nn.Conv2d(f3, 3, 3, 1, 1)
        with torch.no_grad():  # start facing the camera, n = (0, 0, 1)
            self.head.bias.copy_(torch.tensor([0.0, 0.0, 1.0]))
        self.refine = nn.ModuleDict({f"s{s}": NormalRefinement(ch, width) for s, ch in ((2, f2), (1, f1), (0, f0))})

    def forward(
        self,
        volume: torch.Tensor,
        skip2: torch.Tensor,
        skip1: torch.Tensor,
        left_pyramid: list[torch.Tensor],
        right_pyramid: list[torch.Tensor],
    ) -> list[torch.Tensor]:
        """Unit normals ``[n_0, n_1, n_2, n_3]``, each (B, 3, H/2^s, W/2^s), disparity-space (§5).

        ``left_pyramid[s]``, ``right_pyramid[s]``: the normalised images average-pooled by 2^s.
        """
        features = self.unet(volume, skip2, skip1, left_pyramid[0])
        normals = {3: unit(self.head(features[0]))}
        for s in (2, 1, 0):
            coarse = upsample2(normals[s + 1])
            residual = self.refine[f"s{s}"](left_pyramid[s], right_pyramid[s], coarse, features[3 - s])
            normals[s] = unit(coarse + residual)
        return [normals[s] for s in range(4)]
