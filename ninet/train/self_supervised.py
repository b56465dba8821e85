"""Losses for pairs without dense ground truth (issue 17): photometric reconstruction and edge-aware smoothness.

A proxy disparity (``ninet proxies``: SGBM, left-right checked) covers 20–65 % of a real pair, mostly the
textured pixels; these two terms reach the rest::

    Ĩ_l(x, y) = I_r(x − d(x, y), y)                                                     (the right view warped)
    ρ(x, y)   = α · (1 − SSIM(I_l, Ĩ_l)) / 2 + (1 − α) · |I_l − Ĩ_l|,   α = 0.85         (Monodepth, Godard 2017)
    L_ph      = mean of ρ over the visible pixels
    L_sm      = mean |∂x d*| e^{−|∂x I_l|} + mean |∂y d*| e^{−|∂y I_l|},   d* = d / mean(d)   (Monodepth2)

A pixel is visible when x − d lies inside the right image and no pixel further right lands left of it
(:func:`occluded_by_prediction`: the prediction's own left-right ordering check, without a second pass
on the mirrored pair). Everything is computed in float32 whatever the autocast dtype (bf16-safe); the
visibility mask is not differentiated.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ninet.models.warp import warp_right_to_left
from ninet.shapes import check_shapes

#: SSIM's stabilising constants for images in [0, 1] (Wang et al. 2004: (0.01 L)², (0.03 L)², L = 1)
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2
#: weight of the SSIM part of the photometric error (Monodepth)
PHOTOMETRIC_ALPHA = 0.85


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM of two images over 3×3 windows (reflection-padded borders).

    SSIM = (2 μx μy + C1)(2 σxy + C2) / ((μx² + μy² + C1)(σx² + σy² + C2)), with window means and
    (biased) variances.

    Args:
        x, y: (B, C, H, W) images in [0, 1].

    Returns:
        (B, C, H, W) SSIM in [−1, 1]; 1 where the windows are equal.
    """
    check_shapes(x=(x, "B C H W"), y=(y, "B C H W"))
    x, y = F.pad(x.float(), (1, 1, 1, 1), mode="reflect"), F.pad(y.float(), (1, 1, 1, 1), mode="reflect")
    mean = lambda t: F.avg_pool2d(t, 3, 1)  # noqa: E731 - the 3×3 window mean
    # (co)variances are shift-invariant: taken about a common per-channel offset, E[x²] − μ² loses less to rounding
    offset = 0.5 * (x.mean(dim=(2, 3), keepdim=True) + y.mean(dim=(2, 3), keepdim=True))
    xc, yc = x - offset, y - offset
    mu_xc, mu_yc = mean(xc), mean(yc)
    mu_x, mu_y = mu_xc + offset, mu_yc + offset
    var_x = mean(xc * xc) - mu_xc**2
    var_y = mean(yc * yc) - mu_yc**2
    cov = mean(xc * yc) - mu_xc * mu_yc
    numerator = (2 * mu_x * mu_y + SSIM_C1) * (2 * cov + SSIM_C2)
    denominator = (mu_x**2 + mu_y**2 + SSIM_C1) * (var_x + var_y + SSIM_C2)
    return numerator / denominator


def occluded_by_prediction(disparity: torch.Tensor) -> torch.Tensor:
    """Left pixels the disparity itself says are hidden in the right view.

    Pixel x lands at r(x) = x − d(x) in the right view. It is occluded when a pixel further right lands
    strictly left of it: r(x) > min_{x' > x} r(x') (that pixel then has the larger disparity, so it is in
    front).

    Args:
        disparity: (B, 1, H, W) left disparity, pixels.

    Returns:
        (B, 1, H, W) bool, True where occluded.
    """
    check_shapes(disparity=(disparity, "B 1 H W"))
    d = disparity.detach().float()
    xs = torch.arange(d.shape[-1], dtype=d.dtype, device=d.device)
    landing = xs - d
    # the minimum landing position over x' > x: a suffix minimum, shifted by one pixel
    suffix_min = torch.flip(torch.cummin(torch.flip(landing, (-1,)), dim=-1).values, (-1,))
    right_of = torch.cat([suffix_min[..., 1:], torch.full_like(suffix_min[..., :1], float("inf"))], dim=-1)
    return landing > right_of


def visible(disparity: torch.Tensor) -> torch.Tensor:
    """(B, 1, H, W) bool: where x − d lands inside the right image and is not occluded (not differentiated)."""
    d = disparity.detach().float()
    xs = torch.arange(d.shape[-1], dtype=d.dtype, device=d.device)
    inside = (xs - d >= 0) & (xs - d <= d.shape[-1] - 1)
    return inside & ~occluded_by_prediction(d)


def photometric_error(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """ρ = α (1 − SSIM(I_l, Ĩ_l)) / 2 + (1 − α) |I_l − Ĩ_l| per pixel, averaged over the colour channels.

    Args:
        left, right: (B, C, H, W) images in [0, 1].
        disparity: (B, 1, H, W) left disparity, pixels.

    Returns:
        (B, 1, H, W) float32 photometric error.
    """
    check_shapes(left=(left, "B C H W"), right=(right, "B C H W"), disparity=(disparity, "B 1 H W"))
    left = left.float()
    warped = warp_right_to_left(right.float(), disparity.float())  # Ĩ_l(x, y) = I_r(x − d, y)
    structure = (1 - ssim(left, warped)).clamp(0, 2) / 2
    intensity = (left - warped).abs()
    return (PHOTOMETRIC_ALPHA * structure + (1 - PHOTOMETRIC_ALPHA) * intensity).mean(dim=1, keepdim=True)


def photometric_loss(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """L_ph: the mean photometric error ρ over the visible pixels of the batch (0 where none is visible).

    Args:
        left, right: (B, C, H, W) images in [0, 1].
        disparity: (B, 1, H, W) left disparity, pixels.

    Returns:
        scalar float32 loss.
    """
    error = photometric_error(left, right, disparity)
    mask = visible(disparity).float()
    return (error * mask).sum() / mask.sum().clamp_min(1.0)


def smoothness_loss(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """L_sm: edge-aware first-order smoothness of the mean-normalised disparity d* = d / mean(d).

    Args:
        disparity: (B, 1, H, W) disparity, pixels (its per-image mean normalises it, so the term does not
            favour shrinking every disparity).
        image: (B, C, H, W) the left image in [0, 1] (its gradient, averaged over channels, relaxes the term at edges).

    Returns:
        scalar float32 loss.
    """
    check_shapes(disparity=(disparity, "B 1 H W"), image=(image, "B C H W"))
    d = disparity.float()
    d = d / (d.mean(dim=(2, 3), keepdim=True) + 1e-7)
    image = image.float()
    grad_dx, grad_dy = (d[..., :, 1:] - d[..., :, :-1]).abs(), (d[..., 1:, :] - d[..., :-1, :]).abs()
    image_dx = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(dim=1, keepdim=True)
    image_dy = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(dim=1, keepdim=True)
    return (grad_dx * torch.exp(-image_dx)).mean() + (grad_dy * torch.exp(-image_dy)).mean()


def self_supervised_terms(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor, photometric: float,
                          smoothness: float) -> dict[str, torch.Tensor]:  # fmt: skip
    """``{"photometric": λ_ph L_ph, "smoothness": λ_sm L_sm}``, each only where its weight is not 0.

    Args:
        left, right: (B, C, H, W) images in [0, 1].
        disparity: (B, 1, H, W) left disparity, pixels.
        photometric, smoothness: λ_ph and λ_sm.
    """
    terms: dict[str, torch.Tensor] = {}
    if photometric != 0:
        terms["photometric"] = photometric * photometric_loss(left, right, disparity)
    if smoothness != 0:
        terms["smoothness"] = smoothness * smoothness_loss(disparity, left)
    return terms
