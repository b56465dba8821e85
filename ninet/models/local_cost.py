"""A local cost window around the current disparity, an input of the residual stages and the window matches [R].

The paper's residual stages see the match at the current disparity only through the warped colour
error E_s (§0): one photometric number per channel, no view of the alternatives. A residual then has to
guess which way and how far to move. This module gives each stage the matching cost of the learnt
encoder features at the 2r + 1 disparities d/2^s + k, k = −r … r, around the current estimate (RAFT's
lookup around the current flow, on a 1-D window). It has no weights; the stage's first layers read it
as extra input channels, zero-initialised when a checkpoint without them is grown
(:func:`ninet.checkpoint.load_weights`), so a grown model starts as its checkpoint.
"""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import scale_pixels, upsample2
from ninet.models.encoder import Features
from ninet.models.kernels import unit_correlation as fused_unit_correlation
from ninet.models.kernels import use_fused
from ninet.models.warp import full_precision, warp_right_to_left
from ninet.shapes import check_shapes


def unit_features(features: torch.Tensor) -> torch.Tensor:
    """f̂ = f / ‖f‖ over the channels, in float32: (B, C, H, W) → (B, C, H, W)."""
    return nn.functional.normalize(full_precision(features), dim=1)


def local_correlation(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor, radius: int) -> torch.Tensor:
    """C(k, x, y) = ⟨f̂_l(x, y), f̂_r(x − d(x, y) − k, y)⟩ for k = −r … r, f̂ the features at unit length.

    Cosine similarities in [−1, 1]: the right features are sampled bilinearly (border padding, as every
    warp here) at the current disparity shifted by each whole offset k.

    Args:
        left, right: (B, C, H, W) features of the two views at one scale.
        disparity: (B, 1, H, W) current disparity in the pixels of this scale; not differentiated
            through (the window is read at the estimate, as RAFT's lookup).
        radius: r, the window holds 2r + 1 offsets.

    Returns:
        (B, 2r + 1, H, W), channel j the offset k = j − r.
    """
    return unit_correlation(unit_features(left), unit_features(right), disparity, radius)


def unit_correlation(left_unit: torch.Tensor, right_unit: torch.Tensor, disparity: torch.Tensor, radius: int) -> torch.Tensor:
    """:func:`local_correlation` of features already at unit length (:func:`unit_features`)."""
    check_shapes(left=(left_unit, "B C H W"), right=(right_unit, "B C H W"), disparity=(disparity, "B 1 H W"))
    fusable = left_unit.dtype in (torch.float32, torch.float64) and right_unit.dtype == left_unit.dtype
    if fusable and use_fused(left_unit, right_unit, disparity):  # the C++ kernel (ninet.models.kernels): same values
        return fused_unit_correlation(left_unit, right_unit, disparity, radius)
    k = 2 * radius + 1  # the only size named: a traced (ONNX) graph follows any B, H and W
    offsets = torch.arange(-radius, radius + 1, dtype=torch.float32, device=disparity.device).view(1, k, 1, 1, 1)
    shifted = (full_precision(disparity).detach().unsqueeze(1) + offsets).flatten(0, 1)  # (B·K, 1, H, W)
    repeated = right_unit.unsqueeze(1).expand(-1, k, -1, -1, -1).flatten(0, 1)  # (B·K, C, H, W)
    warped = warp_right_to_left(repeated, shifted).unflatten(0, (-1, k))  # (B, K, C, H, W)
    return (left_unit.unsqueeze(1) * warped).sum(2)


class LocalCost(nn.Module):
    """The cost window at scale s = 3 … 0 from the encoder's features of both views.

    Scale 3 reads the 1/8 features (conv3, before any domain normalisation the correlation applies; only
    the coarse window match reads it),
    scale 2 the 1/4 features (conv2), scale 1 the 1/2 features (conv1), scale 0 the 1/2 features
    upsampled ×2 (the encoder has no full-resolution layer).

    Args:
        radius: r; each scale's window has 2r + 1 channels.
    """

    def __init__(self, radius: int):
        super().__init__()
        self.radius = radius

    @property
    def channels(self) -> int:
        return 2 * self.radius + 1

    def views(self, left: Features, right: Features, scale: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Both views' features at scale ``scale``, at unit length: computed once per scale, read by every
        window at that scale (:meth:`window`)."""
        if scale == 3:
            fl, fr = left.conv3, right.conv3
        elif scale == 2:
            fl, fr = left.conv2, right.conv2
        elif scale == 1:
            fl, fr = left.conv1, right.conv1
        elif scale == 0:
            fl, fr = upsample2(left.conv1), upsample2(right.conv1)
        else:
            raise ValueError(f"the local cost exists at scales 0 … 3, not {scale}")
        return unit_features(fl), unit_features(fr)

    def window(self, views: tuple[torch.Tensor, torch.Tensor], disparity: torch.Tensor, scale: int) -> torch.Tensor:
        """(B, 2r + 1, H_s, W_s) from :meth:`views` for a disparity (B, 1, H_s, W_s) in full-resolution pixels."""
        return unit_correlation(*views, scale_pixels(disparity, scale), self.radius)

    def forward(self, left: Features, right: Features, disparity: torch.Tensor, scale: int) -> torch.Tensor:
        """(B, 2r + 1, H_s, W_s) at scale ``scale`` for a disparity (B, 1, H_s, W_s) in full-resolution pixels."""
        return self.window(self.views(left, right, scale), disparity, scale)
