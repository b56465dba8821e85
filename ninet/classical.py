"""OpenCV semi-global matching: the classical reference beside the network, and the pseudo-normal teacher."""

from __future__ import annotations

import cv2
import numpy as np


def sgbm_disparity(left: np.ndarray, right: np.ndarray, max_disp: int = 192, block: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV StereoSGBM (3-way) with the usual KITTI settings.

    Args:
        left, right: (H, W, 3) uint8 RGB, rectified.
        max_disp: disparity search range in pixels (rounded up to a multiple of 16).
        block: matching block size (odd).

    Returns:
        disparity (H, W) float32 pixels (0 where invalid) and valid (H, W) bool.
    """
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


def fill_holes(disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid pixels along each row with the smaller of the nearest valid values to their left
    and right (background-favouring, as the KITTI devkit interpolates); rows without any valid
    pixel take the image's median. (H, W) float32 → (H, W) float32, dense."""
    h, w = disparity.shape
    if valid.all():
        return disparity.astype(np.float32)
    cols = np.arange(w)[None, :].repeat(h, 0)
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.flip(np.minimum.accumulate(np.flip(np.where(valid, cols, w), 1), axis=1), 1)
    rows = np.arange(h)[:, None].repeat(w, 1)
    big = np.float32(np.inf)
    from_left = np.where(left_idx >= 0, disparity[rows, np.clip(left_idx, 0, w - 1)], big)
    from_right = np.where(right_idx < w, disparity[rows, np.clip(right_idx, 0, w - 1)], big)
    filled = np.where(valid, disparity, np.minimum(from_left, from_right))
    fallback = float(np.median(disparity[valid])) if valid.any() else 0.0
    return np.where(np.isfinite(filled), filled, fallback).astype(np.float32)
