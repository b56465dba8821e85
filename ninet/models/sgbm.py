"""OpenCV SGBM, the project's classical full-range matcher, and its left-right-checked disparity [R].

:func:`sgbm_disparity` is the matcher every other part uses: the SGBM backend
(:class:`ninet.predict.sgbm.SGBMPredictor`, holes filled), the teacher proxies
(:func:`ninet.pseudo_labels.sgbm_proxy`) and the band match's classical prior (Eq. B0 of
:mod:`ninet.models.band_sgm`), all through :func:`checked_sgbm` where only the pixels both views agree on
are wanted. It lives beside the models, below the predictors, because the band match, which runs inside
:class:`ninet.models.ninet.NINet` at inference, needs it.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ninet.errors import DataError
from ninet.models.left_right import left_right_consistent

#: the left-right check's tolerance of :func:`checked_sgbm`, px
LR_MAX_DIFF_PX = 1.0


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disp: int = 192, block: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV StereoSGBM (3-way) with the usual KITTI settings.

    Args:
        left, right: (H, W, 3) uint8 RGB, rectified.
        max_disp: disparity search range in pixels (rounded up to a multiple of 16).
        block: matching block size (odd).

    Returns:
        disparity (H, W) float32 pixels (0 where invalid) and valid (H, W) bool.
    """
    import cv2  # here, not at import: ninet.models loads this module, and most of its users never run SGBM

    num = int(np.ceil(max_disp / 16) * 16)
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num,
        blockSize=block,
        P1=8 * 3 * block * block,
        P2=32 * 3 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    grey = lambda image: cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)  # noqa: E731
    raw = matcher.compute(grey(left), grey(right)).astype(np.float32) / 16.0
    valid = raw > 0
    return np.where(valid, raw, 0).astype(np.float32), valid


def search_range(max_disp: float, width: int) -> int:
    """SGBM's ``numDisparities``: ``max_disp`` rounded up to a multiple of 16, kept below the image width
    as OpenCV requires.

    Raises:
        DataError: the image is too narrow (≤ 16 px) for any search range.
    """
    search = min(16 * math.ceil(max_disp / 16), 16 * ((width - 1) // 16))
    if search < 16:
        raise DataError(f"{width} px wide, too narrow for SGBM (at least 17 px)")
    return search


def checked_sgbm(left: np.ndarray, right: np.ndarray, max_disp: float, max_diff: float = LR_MAX_DIFF_PX) -> np.ndarray:
    """SGBM's left disparity where x − d_L(x) lies in the right view and SGBM on the mirrored pair, the
    right view's, points back from there within ``max_diff`` px
    (:func:`ninet.models.left_right.left_right_consistent`), NaN elsewhere.

    Args:
        left, right: (H, W, 3) uint8 RGB, rectified.
        max_disp: the search range, pixels (:func:`search_range` keeps it below the width).
        max_diff: the left-right tolerance, pixels.

    Returns:
        (H, W) float32 pixels, NaN where SGBM gave no disparity or the views disagree.

    Raises:
        DataError: the images are too narrow for SGBM.
    """
    search = search_range(max_disp, left.shape[1])
    d_left, v_left = sgbm_disparity(left, right, search)
    mirrored, v_mirrored = sgbm_disparity(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]), search)
    as_map = lambda d, v: torch.from_numpy(np.where(v, d, np.nan).astype(np.float32))[None, None]  # noqa: E731
    d_l, d_r = as_map(d_left, v_left), as_map(np.ascontiguousarray(mirrored[:, ::-1]), np.ascontiguousarray(v_mirrored[:, ::-1]))
    lands = np.arange(left.shape[1]) - np.round(d_left) >= 0  # x − round(d_L(x)) inside the right view
    keep = lands & left_right_consistent(d_l, d_r, max_diff)[0, 0].numpy()
    return np.where(keep, d_left, np.nan).astype(np.float32)


def sgbm_prior(left: torch.Tensor, right: torch.Tensor, max_disp: float) -> torch.Tensor:
    """:func:`checked_sgbm` of a batch of (B, 3, H, W) RGB views in [0, 1] → (B, 1, H, W) float32 pixels, NaN
    where not checked (everywhere on views too narrow for SGBM)."""
    if left.shape[-1] <= 16:
        return torch.full_like(left[:, :1], math.nan, dtype=torch.float32)
    as_uint8 = lambda x: (x.detach().float().clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).cpu().numpy()  # noqa: E731
    maps = [torch.from_numpy(checked_sgbm(as_uint8(l), as_uint8(r), max_disp)) for l, r in zip(left, right)]
    return torch.stack(maps)[:, None].to(left.device)
