"""Disparity-space surface normals from a disparity map: the normal ground truth of §5.

On a rectified pair a 3-D plane is a disparity plane d = a·x + b·y + c, so its disparity-space
normal (−∂d/∂x, −∂d/∂y, 1)/‖·‖ is constant per plane and needs no intrinsics. The gradients are
3×3 Scharr (default) or Sobel filters; with ``normalised=True`` (the default here) the kernel is
divided by its weight (Scharr ÷ 32, Sobel ÷ 8) so that it is a true derivative and a plane gives
exactly (−a, −b, 1)/‖·‖. ``normalised=False`` is the authors' unnormalised kernel (≈ 32·∂d/∂x for
Scharr): a plane gives (−32a, −32b, 1)/‖·‖.

Every sample's normals (datasets, synthetic scenes, KITTI pseudo normals) and every prediction's are
true-derivative normals (gain 1). The network learns the kernel its config declares
(``NINetConfig.normal_gain``, by default the authors' gain 32, §5): :mod:`ninet.data.pyramid` converts the
targets to it and :func:`ninet.geometry.rescale_normals` converts between gains exactly.

A normal is valid where its whole 3×3 window is valid ground truth and inside the image, so
invalid pixels (zero-filled before the convolution) never reach a valid normal.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ninet.errors import ConfigError, ShapeError
from ninet.shapes import check_shapes

#: the x-derivative kernels (y is the transpose) and their weights ∑|w| / 2
_KERNELS: dict[str, tuple[list[list[float]], float]] = {
    "scharr": ([[-3.0, 0.0, 3.0], [-10.0, 0.0, 10.0], [-3.0, 0.0, 3.0]], 32.0),
    "sobel": ([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], 8.0),
}


def gradient_kernels(
    kernel: str = "scharr", normalised: bool = True, dtype: torch.dtype = torch.float32, device=None
) -> torch.Tensor:
    """The (2, 1, 3, 3) weight of the x- and y-derivative filters, for ``F.conv2d``.

    Args:
        kernel: ``"scharr"`` or ``"sobel"``.
        normalised: divide by 32 (Scharr) or 8 (Sobel), so a filter response is ∂d/∂x in
            disparity pixels per pixel.
        dtype, device: of the returned tensor.

    Returns:
        (2, 1, 3, 3): channel 0 is g_x (positive where d grows to the right), 1 is g_y (grows downwards).

    Raises:
        ConfigError: for an unknown kernel name, listing the known ones.
    """
    if kernel not in _KERNELS:
        raise ConfigError(f"unknown gradient kernel '{kernel}'; known kernels: {', '.join(_KERNELS)}")
    values, weight = _KERNELS[kernel]
    kx = torch.tensor(values, dtype=dtype, device=device)
    if normalised:
        kx = kx / weight
    return torch.stack((kx, kx.t())).unsqueeze(1)


def kernel_gain(kernel: str = "scharr", normalised: bool = True) -> float:
    """The gain of :func:`gradient_kernels` over a true derivative: 1 normalised, else 32 (Scharr) or 8 (Sobel).

    Raises:
        ConfigError: for an unknown kernel name.
    """
    if kernel not in _KERNELS:
        raise ConfigError(f"unknown gradient kernel '{kernel}'; known kernels: {', '.join(_KERNELS)}")
    return 1.0 if normalised else _KERNELS[kernel][1]


def _check_valid(disparity: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    if valid is None:
        return torch.ones_like(disparity, dtype=torch.bool)
    check_shapes(check_shapes(disparity=(disparity, "B 1 H W")), valid=(valid, "B 1 H W"))
    if valid.dtype != torch.bool:
        raise ShapeError(f"valid: expected a bool tensor, got {valid.dtype}")
    return valid


def normals_from_disparity(
    disparity: torch.Tensor,
    valid: torch.Tensor | None = None,
    kernel: str = "scharr",
    normalised: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Disparity-space normals n = normalise(−g_x, −g_y, 1) of a dense disparity map (§5).

    Args:
        disparity: (B, 1, H, W) float, disparity in pixels (of this resolution; see
            :func:`normal_pyramid` for coarser scales).
        valid: (B, 1, H, W) bool, the pixels with ground truth; None means all. Invalid values
            (NaN and inf included) are zero-filled before the convolution.
        kernel: ``"scharr"`` ([[-3,0,3],[-10,0,10],[-3,0,3]], the authors') or ``"sobel"``
            ([[-1,0,1],[-2,0,2],[-1,0,1]]); the y filter is the transpose.
        normalised: divide the kernel by 32 (Scharr) / 8 (Sobel) to make it a true derivative
            (default); False is the authors' unnormalised kernel.

    Returns:
        normals: (B, 3, H, W) unit vectors (x, y, z) with z > 0, dtype of ``disparity``; (0, 0, 1)
            where not valid.
        normal_valid: (B, 1, H, W) bool, True where the whole 3×3 window is valid and inside the
            image (the one-pixel border is never valid).

    Raises:
        ShapeError: for a shape other than (B, 1, H, W), ``valid`` of another shape or not bool.
        ConfigError: for an unknown kernel.

    Example:
        >>> ys, xs = torch.meshgrid(torch.arange(5.0), torch.arange(6.0), indexing="ij")
        >>> n, ok = normals_from_disparity((0.5 * xs + 10.0).view(1, 1, 5, 6))
        >>> [round(v, 4) for v in n[0, :, 2, 2].tolist()], int(ok.sum())
        ([-0.4472, -0.0, 0.8944], 12)
    """
    check_shapes(disparity=(disparity, "B 1 H W"))
    if not disparity.is_floating_point():
        raise ShapeError(f"disparity: expected a float tensor, got {disparity.dtype}")
    valid = _check_valid(disparity, valid)
    weight = gradient_kernels(kernel, normalised, dtype=disparity.dtype, device=disparity.device)

    filled = torch.where(valid, disparity, torch.zeros((), dtype=disparity.dtype, device=disparity.device))
    g = F.conv2d(F.pad(filled, (1, 1, 1, 1), mode="replicate"), weight)  # (B, 2, H, W): g_x, g_y
    n = torch.cat((-g, torch.ones_like(g[:, :1])), dim=1)
    n = n / torch.linalg.vector_norm(n, dim=1, keepdim=True)

    # valid iff no invalid pixel in the 3×3 window (max-pool of the invalid mask) and not on the border
    invalid = F.max_pool2d((~valid).to(disparity.dtype), kernel_size=3, stride=1, padding=1) > 0
    normal_valid = ~invalid
    normal_valid[..., :1, :] = False
    normal_valid[..., -1:, :] = False
    normal_valid[..., :, :1] = False
    normal_valid[..., :, -1:] = False
    up = torch.zeros_like(n)
    up[:, 2] = 1.0
    return torch.where(normal_valid, n, up), normal_valid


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
    valid = _check_valid(disparity, valid)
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
    valid = _check_valid(disparity, valid)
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
