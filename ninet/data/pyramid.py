"""The ground-truth pyramid: a batch's disparity and normal targets at scale s = 0 (full) … 3 (1/8).

The disparity is pooled 2^s×2^s without dividing its values (§0: every scale is in
full-resolution pixels), the normals are converted to the kernel gain the network learns
(``NINetConfig.normal_gain``), pooled and renormalised (:func:`targets_at_scale`).
The losses of :mod:`ninet.train.losses` compare each output scale with these targets.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from ninet.data.normals import downsample_disparity
from ninet.errors import ConfigError, ShapeError
from ninet.geometry import rescale_normals
from ninet.shapes import check_shapes

#: the pyramid's scales, finest first: s = 0 (full), 1 (1/2), 2 (1/4), 3 (1/8)
NUM_SCALES = 4


def check_mask(mask: torch.Tensor, name: str = "valid") -> None:
    """Raise :class:`ShapeError` unless ``mask`` is a bool tensor."""
    if mask.dtype != torch.bool:
        raise ShapeError(f"{name}: expected a bool tensor, got {mask.dtype}")


def reduction_dtype(*tensors: torch.Tensor) -> torch.dtype:
    """At least float32, so half-precision maps are reduced in float32."""
    dtype = torch.float32
    for t in tensors:
        dtype = torch.promote_types(dtype, t.dtype)
    return dtype


def targets_at_scale(
    batch_disparity: torch.Tensor,
    batch_valid: torch.Tensor,
    normals: torch.Tensor | None,
    normal_valid: torch.Tensor | None,
    normal_weight: torch.Tensor | None,
    scale: int,
    max_disp: float,
    normal_gain: float = 1.0,
) -> dict[str, torch.Tensor]:
    """The ground truth at scale s, of size (H // 2^s, W // 2^s) (trailing pixels dropped).

    Disparity: the valid-aware 2^s×2^s mean of :func:`~ninet.data.normals.downsample_disparity`,
    values not divided (full-resolution pixels, §0). A pixel outside (0, max_disp) is invalid
    *before* pooling, so a block is valid only if all its pixels are valid and in range (and its
    mean then is in range too; that is checked as well).

    Normals: the sample's true-derivative normals converted to ``normal_gain``
    (:func:`~ninet.geometry.rescale_normals`: a plane d = a·x + b·y + c gets (−g·a, −g·b, 1)/‖·‖,
    exactly the normal of the gain-g kernel), then the block mean, renormalised to unit length; a block
    is normal-valid only if all its pixels are. On a disparity plane this equals the Sobel/Scharr
    normal of the downsampled disparity ÷ 2^s (what §5 prescribes; a plane has the same normal at
    every scale), and unlike recomputing normals from pooled disparity it carries exact synthetic
    normals and KITTI pseudo normals (which have no dense disparity to differentiate) to every
    scale. The weight is the block mean of ``normal_weight`` (e.g. a 2×2 block of 1.5, 1.5, 1.0,
    0.5 gets 1.125).

    Args:
        batch_disparity: (B, 1, H, W) ground-truth disparity, full-resolution pixels.
        batch_valid: (B, 1, H, W) bool.
        normals: (B, 3, H, W) unit true-derivative (gain 1) disparity-space normals, or None to skip the
            normal targets.
        normal_valid: (B, 1, H, W) bool (needed with ``normals``).
        normal_weight: (B, 1, H, W) float ≥ 0, or None for 1 where normal-valid.
        scale: s ≥ 0; the block size is 2^s.
        max_disp: full-resolution pixels.
        normal_gain: the kernel gain of the normals the network learns (1, or 32 for the authors' kernel).

    Returns:
        ``{"disparity": (B, 1, h, w) full-res pixels, "valid": (B, 1, h, w) bool}`` plus, with
        ``normals``, ``"normals": (B, 3, h, w)`` unit ((0, 0, 1) where not valid),
        ``"normal_valid": (B, 1, h, w)`` bool and ``"normal_weight": (B, 1, h, w)`` (0 where not
        valid); h = H // 2^s, w = W // 2^s.

    Raises:
        ShapeError: for mismatched shapes or non-bool masks.
        ConfigError: for a negative scale.
    """
    dims = check_shapes(disparity=(batch_disparity, "B 1 H W"), valid=(batch_valid, "B 1 H W"))
    check_mask(batch_valid)
    if scale < 0:
        raise ConfigError(f"scale must be ≥ 0, got {scale}")
    factor = 2**scale
    in_range = batch_valid & (batch_disparity > 0) & (batch_disparity < max_disp)
    disparity, valid = downsample_disparity(batch_disparity, in_range, factor)
    out = {"disparity": disparity, "valid": valid & (disparity > 0) & (disparity < max_disp)}
    if normals is None:
        return out

    if normal_valid is None:
        raise ShapeError("normal_valid: needed with normals")
    check_shapes(dims, normals=(normals, "B 3 H W"), normal_valid=(normal_valid, "B 1 H W"))
    check_mask(normal_valid, "normal_valid")
    if normal_weight is not None:
        check_shapes(dims, normal_weight=(normal_weight, "B 1 H W"))
    dtype = reduction_dtype(normals)
    zero = torch.zeros((), dtype=dtype, device=normals.device)
    mask = normal_valid.to(dtype)
    weight = mask if normal_weight is None else torch.where(normal_valid, normal_weight.to(dtype), zero)
    n = torch.where(normal_valid, rescale_normals(normals.to(dtype), 1.0, normal_gain, axis=1), zero)  # NaN-safe
    if factor > 1:
        n = F.avg_pool2d(n, factor, stride=factor)
        weight = F.avg_pool2d(weight, factor, stride=factor)
        n_valid = F.avg_pool2d(mask, factor, stride=factor) >= 1.0 - 1e-6
    else:
        n_valid = normal_valid
    n = n / torch.linalg.vector_norm(n, dim=1, keepdim=True).clamp_min(torch.finfo(dtype).tiny)
    up = torch.zeros_like(n)
    up[:, 2] = 1.0
    out["normals"] = torch.where(n_valid, n, up)
    out["normal_valid"] = n_valid
    out["normal_weight"] = torch.where(n_valid, weight, zero)
    return out


def batch_targets(
    batch: Any, device: torch.device, scale: int, max_disp: float, with_normals: bool, normal_gain: float = 1.0
) -> dict[str, torch.Tensor]:
    """:func:`targets_at_scale` of a :class:`~ninet.data.sample.StereoBatch` (its ``disparity``, ``valid`` and,
    ``with_normals``, ``normals``, ``normal_valid``, ``normal_weight``), moved to ``device``; normals of
    ``normal_gain``."""

    def move(t: torch.Tensor | None) -> torch.Tensor | None:
        return None if t is None else t.to(device)

    return targets_at_scale(
        move(batch.disparity),
        move(batch.valid),
        move(batch.normals) if with_normals else None,
        move(batch.normal_valid) if with_normals else None,
        move(getattr(batch, "normal_weight", None)) if with_normals else None,
        scale,
        max_disp,
        normal_gain,
    )
