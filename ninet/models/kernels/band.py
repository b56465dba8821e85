"""The band match's four SGM paths (Eq. B2 of :mod:`ninet.models.band_sgm`), summed, in C++; inference only."""

from __future__ import annotations

import torch

from ninet.models.kernels.loader import require


def band_aggregate(cost: torch.Tensor, centre: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """The fused :func:`ninet.models.band_sgm.semi_global_cost`: S = Σ_r L_r over the four scanline paths.

    Args:
        cost: (B, K, H, W) float32 band costs.
        centre: (B, 1, H, W) integer-valued band centres c, pixels.
        p1, p2: Eq. B2's penalties.

    Returns:
        (B, K, H, W) float32; no gradient.
    """
    return require().band_aggregate(cost.contiguous(), centre[:, 0].long().contiguous(), float(p1), float(p2))
