"""The one output type every NINet variant returns, in training and in inference."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class StereoOutput:
    """What ``model(left, right)`` returns.

    Attributes:
        disparity: (B, 1, H, W) full-resolution disparity, pixels, at the input's size.
        disparities: ``[d_0, d_1, d_2, d_3]``, d_s (B, 1, ⌈H/2^s⌉, ⌈W/2^s⌉), all in full-resolution pixels.
        normals: (B, 3, H, W) unit disparity-space normals: the sub-net's n_0, or at inference with
            ``disparity_normal_sigma`` > 0 those of ``disparity`` itself; None without either.
        normal_pyramid: the sub-net's ``[n_0 … n_3]`` or None.
        normal_gain: the gain g of the kernel the normals follow, n ∝ (−g·∂d/∂x, −g·∂d/∂y, 1) (1 or 32,
            ``NINetConfig.normal_gain``; :func:`ninet.geometry.rescale_normals` converts).
        confidence: (B, 1, H, W) in (0, 1), or None without propagation.
        confidence_pyramid: ``[c_0 … c_3]`` or None.
        rated_disparities: ``[d̂_0 … d̂_3]``, the disparity c_s was predicted for (entering scale s, before
            its propagation), same shapes and units as ``disparities``; None without propagation.
    """

    disparity: torch.Tensor
    disparities: list[torch.Tensor]
    normals: torch.Tensor | None = None
    normal_pyramid: list[torch.Tensor] | None = None
    confidence: torch.Tensor | None = None
    confidence_pyramid: list[torch.Tensor] | None = None
    normal_gain: float = 1.0
    rated_disparities: list[torch.Tensor] | None = None
