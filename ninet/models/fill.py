"""Background fill along the rows of a disparity map: the KITTI devkit's interpolation of holes.

A pixel to fill takes the smaller of the nearest kept disparities to its left and to its right on its row.
The smaller one is the farther surface: a hole next to a depth edge is usually the background half-
occluded by the foreground, so the devkit (and SGBM's users) fill towards the background. A row without
any kept pixel takes the median of the image's kept pixels (0 where there is none).

Used on SGBM's holes (:func:`ninet.predict.sgbm.fill_holes`) and on the band match's pixels of low
uniqueness (:func:`ninet.models.band_sgm.band_sgm`, Eq. B5).
"""

from __future__ import annotations

import torch

from ninet.shapes import check_shapes


def _median(values: torch.Tensor) -> torch.Tensor:
    """The median of a 1-D tensor, the two middle values averaged for an even count (as NumPy's)."""
    v, n = values.sort().values, values.numel()
    return (v[(n - 1) // 2] + v[n // 2]) / 2


def background_fill(disparity: torch.Tensor, source: torch.Tensor, target: torch.Tensor | None = None) -> torch.Tensor:
    """Fill ``target`` pixels from the nearest ``source`` pixels of their row, the smaller of left and right.

    Args:
        disparity: (B, 1, H, W) float, pixels.
        source: (B, 1, H, W) bool, the pixels to fill from (their values finite).
        target: (B, 1, H, W) bool, the pixels to fill; None: every pixel not in ``source``. A pixel in both
            keeps its value.

    Returns:
        (B, 1, H, W), ``disparity`` with the ``target`` pixels filled; a row without a ``source`` pixel takes
        the median of the image's ``source`` pixels, an image without any takes 0.

    Example:
        >>> d = torch.tensor([[[[5.0, 0.0, 0.0, 2.0, 0.0]]]])
        >>> background_fill(d, d > 0)[0, 0, 0].tolist()
        [5.0, 2.0, 2.0, 2.0, 2.0]
    """
    check_shapes(check_shapes(disparity=(disparity, "B 1 H W")), source=(source, "B 1 H W"))
    target = ~source if target is None else target & ~source
    if not bool(target.any()):
        return disparity
    width = disparity.shape[-1]
    cols = torch.arange(width, device=disparity.device).expand(disparity.shape)
    left = torch.where(source, cols, -1).cummax(-1).values  # nearest source at or left of each pixel
    right = torch.where(source, cols, width).flip(-1).cummin(-1).values.flip(-1)  # at or right of it
    inf = torch.full_like(disparity, float("inf"))
    from_left = torch.where(left >= 0, disparity.gather(-1, left.clamp(0, width - 1)), inf)
    from_right = torch.where(right < width, disparity.gather(-1, right.clamp(0, width - 1)), inf)
    filled = torch.minimum(from_left, from_right)
    empty = torch.isinf(filled)
    if bool((empty & target).any()):  # a row to fill without a source pixel: the image's median (a sort, so only then)
        fallback = torch.stack([_median(d[s]) if bool(s.any()) else d.new_zeros(()) for d, s in zip(disparity, source)])
        filled = torch.where(empty, fallback.view(-1, 1, 1, 1).to(filled.dtype), filled)
    return torch.where(target, filled, disparity)
