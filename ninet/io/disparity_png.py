"""KITTI disparity PNGs (Stereo 2012 and 2015): uint16, disparity = value / 256, 0 = no ground truth."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from ninet.errors import DataError, ShapeError
from ninet.io.files import decode_image, describe_image, describe_start, read_bytes, write_bytes

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: KITTI stores disparity in 1/256 px steps
KITTI_SCALE = 256.0


def read_kitti_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI disparity PNG (``disp_occ_0/000000_10.png``, ``disp_noc/…``, …).

    Args:
        path: a 16-bit single-channel PNG.

    Returns:
        ``(disparity, valid)``: disparity float32 (H, W) in pixels, value / 256, 0.0 where there is
        no ground truth; valid bool (H, W), True where the stored value is > 0.

    Raises:
        DataError: one line starting with the path: missing, empty or undecodable file, not a PNG
        (says what it looks like), or a PNG that is not 16-bit single-channel (says what it is,
        e.g. "got 8-bit 3-channel").
    """
    path, data = read_bytes(path, "KITTI disparity PNG")
    if not data.startswith(_PNG_SIGNATURE):
        raise DataError(f"{path}: not a PNG file (expected a KITTI 16-bit disparity PNG): {describe_start(data)}")
    value = decode_image(path, data, "a KITTI disparity PNG")
    if value.dtype != np.uint16 or value.ndim != 2:
        raise DataError(f"{path}: expected a 16-bit single-channel KITTI disparity PNG, got {describe_image(value)}")
    valid = value > 0
    disparity = value.astype(np.float32) / np.float32(KITTI_SCALE)
    return disparity, valid


def write_kitti_disparity(
    path: str | os.PathLike, disparity: np.ndarray, valid: np.ndarray | None = None
) -> Path:
    """Write a KITTI disparity PNG: uint16 round(d · 256), 0 where invalid.

    Values on the 1/256 px grid in [1/256, 255.996] read back exactly with
    :func:`read_kitti_disparity`. A pixel is written as 0 (no ground truth) where ``valid`` is
    False, where ``disparity`` is NaN or ±inf, and where round(d · 256) ≤ 0 (d < 1/512 px, negative
    d); values above 65535 / 256 ≈ 256 px are clipped to 65535.

    Args:
        path: destination ``.png``; parent folders are created.
        disparity: (H, W) real numbers, pixels.
        valid: optional bool (H, W); pixels where it is False are written as 0.

    Returns:
        The path written.

    Raises:
        ShapeError: ``disparity`` is not (H, W) real-valued, or ``valid`` has another shape.
        DataError: the file cannot be encoded or written.
    """
    disparity = np.asarray(disparity)
    if disparity.ndim != 2 or disparity.dtype.kind not in "biuf" or 0 in disparity.shape:
        raise ShapeError(f"disparity: expected real numbers of shape (H, W), got {disparity.dtype} {disparity.shape}")
    scaled = disparity.astype(np.float64) * KITTI_SCALE
    keep = np.isfinite(scaled)
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != disparity.shape:
            raise ShapeError(f"valid: expected shape {disparity.shape} (as disparity), got {valid.shape}")
        keep &= valid.astype(bool)
    value = np.where(keep, np.clip(np.rint(np.where(keep, scaled, 0.0)), 0, 65535), 0).astype(np.uint16)
    try:
        ok, encoded = cv2.imencode(".png", value)
    except cv2.error as error:
        raise DataError(f"{Path(path)}: cannot encode the disparity as PNG: {error}") from error
    if not ok:
        raise DataError(f"{Path(path)}: cannot encode the disparity as PNG")
    return write_bytes(path, encoded.tobytes())
