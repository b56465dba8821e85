"""Normal ground truth at the network's scales (§5): valid-aware disparity pooling and the pyramid of targets.

The normals themselves are :func:`ninet.disparity_normals.normals_from_disparity`; this module pools the
ground truth to the scales the losses read and wraps the formula for NumPy maps.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ninet.disparity_normals import normals_from_disparity, valid_mask
from ninet.errors import ConfigError, ShapeError
from ninet.shapes import check_shapes


def downsample_disparity(
    disparity: torch.Tensor, valid: torch.Tensor | None = None, factor: int = 2
) -> tuple[torch.Tensor, torch.Tensor]:
    """Valid-aware average pooling of a disparity map by ``factor`` (§0: values are not divided).

    Each ``factor``×``factor`` block becomes the mean of its valid pixels. A block is valid only if
    *all* its pixels are valid: a partly valid block straddles the edge of the ground truth (often
    a depth edge or an occlusion), where a mean over its valid part is a biased sample, so it is
    masked out of the losses at that scale. Its value is still the mean of the valid pixels (0 for
    a block without any), so the map stays finite. Trailing rows/columns that do not fill a block
    are dropped (H_s = H // factor).

    Args:
        disparity: (B, 1, H, W) float, full-resolution pixels.
        valid: (B, 1, H, W) bool, or None for all valid.
        factor: block size, ≥ 1 (2^s for scale s).

    Returns:
        disparity_s: (B, 1, H // factor, W // factor), still in full-resolution pixels.
        valid_s: (B, 1, H // factor, W // factor) bool, True where the whole block is valid.
    """
    check_shapes(disparity=(disparity, "B 1 H W"))
    valid = valid_mask(disparity, valid)
    if factor < 1:
        raise ConfigError(f"factor must be ≥ 1, got {factor}")
    if factor == 1:
        return disparity, valid
    w = valid.to(disparity.dtype)
    filled = torch.where(valid, disparity, torch.zeros((), dtype=disparity.dtype, device=disparity.device))
    total = F.avg_pool2d(filled, factor, stride=factor)
    count = F.avg_pool2d(w, factor, stride=factor)
    mean = total / count.clamp_min(torch.finfo(disparity.dtype).tiny)
    return torch.where(count > 0, mean, torch.zeros_like(mean)), count >= 1.0 - 1e-6


def normal_pyramid(
    disparity: torch.Tensor,
    valid: torch.Tensor | None = None,
    scales: int = 4,
    **kw,
) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Normal ground truth at scales s = 0 … scales − 1 (§5: "on (downsampled d_gt) / 2^s").

    At scale s the disparity is pooled by :func:`downsample_disparity` (mean over the valid pixels
    of each 2^s×2^s block; a block with any invalid pixel is invalid), its values divided by 2^s
    into the pixels of that scale, and passed to :func:`normals_from_disparity`. A plane
    d = a·x + b·y + c therefore has the same normal (−a, −b, 1)/‖·‖ at every scale.

    Args:
        disparity: (B, 1, H, W) float, full-resolution pixels.
        valid: (B, 1, H, W) bool, or None for all valid.
        scales: number of scales (4: full, 1/2, 1/4, 1/8).
        **kw: ``kernel`` and ``normalised``, passed to :func:`normals_from_disparity`.

    Returns:
        ``scales`` pairs ``(normals (B, 3, H_s, W_s), normal_valid (B, 1, H_s, W_s) bool)``,
        H_s = H // 2^s, finest first.
    """
    check_shapes(disparity=(disparity, "B 1 H W"))
    valid = valid_mask(disparity, valid)
    out = []
    for s in range(scales):
        d_s, valid_s = downsample_disparity(disparity, valid, 2**s)
        out.append(normals_from_disparity(d_s / 2**s, valid_s, **kw))
    return out


def normals_from_disparity_np(
    disparity: np.ndarray, valid: np.ndarray | None = None, kernel: str = "scharr", normalised: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """NumPy convenience wrapper of :func:`normals_from_disparity` for one map.

    Args:
        disparity: (H, W) float, pixels.
        valid: (H, W) bool, or None for all valid.
        kernel, normalised: as in :func:`normals_from_disparity`.

    Returns:
        normals: (H, W, 3) float32 unit vectors; (0, 0, 1) where not valid.
        normal_valid: (H, W) bool.
    """
    disparity = np.asarray(disparity)
    if disparity.ndim != 2:
        raise ShapeError(f"disparity: expected shape (H, W), got {disparity.shape}")
    d = torch.from_numpy(np.ascontiguousarray(disparity, dtype=np.float32)).view(1, 1, *disparity.shape)
    v = None
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != disparity.shape:
            raise ShapeError(f"valid: expected shape {disparity.shape}, got {valid.shape}")
        v = torch.from_numpy(np.ascontiguousarray(valid, dtype=bool)).view(1, 1, *valid.shape)
    with torch.no_grad():
        n, ok = normals_from_disparity(d, v, kernel=kernel, normalised=normalised)
    return n[0].permute(1, 2, 0).contiguous().numpy(), ok[0, 0].numpy()
