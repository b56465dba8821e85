"""Disparity-space surface normals of a disparity map (§5): the normal ground truth, and the normals of an estimate.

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

An *estimate's* normals (:func:`surface_normals`) are the same formula on the estimate smoothed by a
Gaussian first: a matcher's disparity is exact to a fraction of a pixel, and at the gain normals are
shown at (32) a gradient error of 0.03 px/px already tilts a normal by 45°.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ninet.errors import ConfigError, ShapeError
from ninet.shapes import check_shapes

#: the x-derivative kernels (y is the transpose) and their weights ∑|w| / 2
_KERNELS: dict[str, tuple[list[list[float]], float]] = {
    "scharr": ([[-3.0, 0.0, 3.0], [-10.0, 0.0, 10.0], [-3.0, 0.0, 3.0]], 32.0),
    "sobel": ([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], 8.0),
}


def _kernel(kernel: str) -> tuple[list[list[float]], float]:
    """The x-derivative values and weight of a kernel name. Raises ConfigError for an unknown one."""
    if kernel not in _KERNELS:
        raise ConfigError(f"unknown gradient kernel '{kernel}'; known kernels: {', '.join(_KERNELS)}")
    return _KERNELS[kernel]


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
    values, weight = _kernel(kernel)
    kx = torch.tensor(values, dtype=dtype, device=device)
    if normalised:
        kx = kx / weight
    return torch.stack((kx, kx.t())).unsqueeze(1)


def kernel_gain(kernel: str = "scharr", normalised: bool = True) -> float:
    """The gain of :func:`gradient_kernels` over a true derivative: 1 normalised, else 32 (Scharr) or 8 (Sobel).

    Raises:
        ConfigError: for an unknown kernel name.
    """
    weight = _kernel(kernel)[1]
    return 1.0 if normalised else weight


def valid_mask(disparity: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """``valid`` checked against ``disparity`` (both (B, 1, H, W), bool), or all True where None."""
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
    valid = valid_mask(disparity, valid)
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


def gaussian_smooth(disparity: torch.Tensor, sigma: float) -> torch.Tensor:
    """A separable Gaussian of σ px over the finite pixels of a (B, 1, H, W) map (a normalised convolution).

    Each output is Σ w·d / Σ w over the finite pixels of its (6σ + 1)² window, w the Gaussian
    weight; the image border is replicated. A pixel whose whole window is non-finite stays NaN.

    Args:
        disparity: (B, 1, H, W) float, pixels; NaN or inf where there is no estimate.
        sigma: the Gaussian's standard deviation, pixels; 0 returns ``disparity`` itself.

    Returns:
        (B, 1, H, W), same dtype.

    Example:
        >>> d = torch.zeros(1, 1, 1, 5); d[..., 2] = 1.0
        >>> [round(v, 4) for v in gaussian_smooth(d, 1.0)[0, 0, 0].tolist()]
        [0.054, 0.242, 0.3991, 0.242, 0.054]
    """
    check_shapes(disparity=(disparity, "B 1 H W"))
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"sigma must be a finite number ≥ 0, got {sigma!r}")
    if sigma == 0:
        return disparity
    radius = max(1, math.ceil(3 * sigma))
    t = torch.arange(-radius, radius + 1, dtype=disparity.dtype, device=disparity.device)
    taps = torch.exp(-0.5 * (t / sigma) ** 2)
    taps = taps / taps.sum()

    def blur(x: torch.Tensor) -> torch.Tensor:
        x = F.conv2d(F.pad(x, (radius, radius, 0, 0), mode="replicate"), taps.view(1, 1, 1, -1))
        return F.conv2d(F.pad(x, (0, 0, radius, radius), mode="replicate"), taps.view(1, 1, -1, 1))

    finite = torch.isfinite(disparity)
    weight = finite.to(disparity.dtype)
    total, mass = blur(torch.where(finite, disparity, torch.zeros_like(disparity))), blur(weight)
    return torch.where(mass > 1e-6, total / mass.clamp_min(1e-6), torch.full_like(total, float("nan")))


def surface_normals(disparity: torch.Tensor, sigma: float, normalised: bool = True) -> torch.Tensor:
    """The normals of an estimated disparity map: :func:`normals_from_disparity` of its Gaussian smoothing.

    Args:
        disparity: (B, 1, H, W) float, full-resolution pixels; NaN where there is no estimate.
        sigma: the Gaussian's σ, pixels (:func:`gaussian_smooth`; 0: the map as it is).
        normalised: the kernel (:func:`gradient_kernels`): True gives true-derivative normals (gain 1),
            False the authors' kernel (gain 32, ``NINetConfig.normal_gain``).

    Returns:
        (B, 3, H, W) unit normals, z > 0; (0, 0, 1) next to pixels the smoothed map has no value at.
        The image border is replicated (a border normal sees half the gradient across the border).
    """
    smooth = F.pad(gaussian_smooth(disparity, sigma), (1, 1, 1, 1), mode="replicate")
    return normals_from_disparity(smooth, torch.isfinite(smooth), normalised=normalised)[0][..., 1:-1, 1:-1]
