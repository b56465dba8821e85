"""Stereo images (PNG, PPM, PGM, JPEG) as RGB uint8, and Middlebury 2001/2003 scaled-integer ground truth."""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from ninet.errors import DataError, ShapeError
from ninet.io.files import decode_image, describe_image, read_bytes, write_bytes

#: extension → OpenCV encoder extension, for :func:`write_image`
_WRITE_EXTENSIONS = {".png": ".png", ".jpg": ".jpg", ".jpeg": ".jpg"}


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image as RGB.

    Greyscale is repeated into three equal channels, alpha is dropped, and 16-bit images are
    scaled to 8 bits as round(v / 257) (65535 → 255). Pixels are returned as stored: a JPEG's EXIF
    orientation is not applied (stereo pairs are rectified pixel grids).

    Args:
        path: a PNG, PPM, PGM or JPEG file (anything OpenCV decodes as 8- or 16-bit).

    Returns:
        uint8 (H, W, 3), RGB order, C-contiguous.

    Raises:
        DataError: one line starting with the path: missing, empty, unreadable or undecodable file
        (says what it looks like: HTML page, Git LFS pointer, truncated PNG, …), or a bit depth
        other than 8 or 16.
    """
    path, data = read_bytes(path, "PNG/PPM/PGM/JPEG image")
    image = decode_image(path, data, "an image")
    image = _to_8bit(path, image)
    if image.ndim == 2:
        return np.ascontiguousarray(np.repeat(image[:, :, None], 3, axis=2))
    channels = image.shape[2]
    if channels in (1, 2):  # grey, grey + alpha
        return np.ascontiguousarray(np.repeat(image[:, :, :1], 3, axis=2))
    if channels in (3, 4):  # BGR, BGRA
        return np.ascontiguousarray(image[:, :, 2::-1])
    raise DataError(f"{path}: expected a grey, RGB or RGBA image, got {describe_image(image)}")


def _to_8bit(path: Path, image: np.ndarray) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)  # == round(v / 257), never a tie
    raise DataError(f"{path}: expected an 8- or 16-bit image, got {describe_image(image)}")


def write_image(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an RGB or greyscale image; the format follows the extension (``.png``, ``.jpg``, ``.jpeg``).

    Args:
        path: destination file; parent folders are created.
        rgb: uint8 (H, W, 3) in RGB order, or uint8 (H, W) greyscale.

    Returns:
        The path written.

    Raises:
        ShapeError: ``rgb`` is not uint8 (H, W, 3) or (H, W).
        DataError: unsupported extension (lists the supported ones), or the file cannot be written.
    """
    path = Path(path)
    extension = _WRITE_EXTENSIONS.get(path.suffix.lower())
    if extension is None:
        raise DataError(
            f"{path}: unsupported image extension {path.suffix!r}; supported: {', '.join(_WRITE_EXTENSIONS)}"
        )
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or not (rgb.ndim == 2 or (rgb.ndim == 3 and rgb.shape[2] == 3)) or 0 in rgb.shape:
        raise ShapeError(f"rgb: expected uint8 (H, W, 3) RGB or (H, W) grey, got {rgb.dtype} {rgb.shape}")
    pixels = rgb if rgb.ndim == 2 else rgb[:, :, ::-1]  # OpenCV encodes BGR
    try:
        ok, encoded = cv2.imencode(extension, np.ascontiguousarray(pixels))
    except cv2.error as error:
        raise DataError(f"{path}: cannot encode the image: {error}") from error
    if not ok:
        raise DataError(f"{path}: cannot encode the image as {extension}")
    return write_bytes(path, encoded.tobytes())


def read_scaled_disparity(path: str | os.PathLike, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Read Middlebury 2001/2003 ground truth: integers with disparity = value / scale, 0 = unknown.

    The scale is per scene (tsukuba 16, venus and the other 2001 scenes 8, teddy/cones 4,
    half-size teddy/cones 2). A 3- or 4-channel image is accepted when its colour channels are equal
    (some ground truths are saved as grey-in-RGB PNGs).

    Args:
        path: an 8-bit (or 16-bit) PGM or PNG.
        scale: stored value per pixel of disparity, > 0.

    Returns:
        ``(disparity, valid)``: disparity float32 (H, W) in pixels, 0.0 where unknown; valid bool
        (H, W), True where the stored value is > 0.

    Raises:
        ValueError: ``scale`` is not a positive finite number.
        DataError: one line starting with the path: missing, empty or undecodable file, a bit depth
        other than 8 or 16, or colour channels that differ (not a greyscale disparity map).
    """
    if not (isinstance(scale, (int, float, np.integer, np.floating)) and math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale: expected a positive number (e.g. 16 for tsukuba), got {scale!r}")
    path, data = read_bytes(path, "disparity image")
    value = decode_image(path, data, "a disparity image")
    if value.dtype not in (np.uint8, np.uint16):
        raise DataError(f"{path}: expected an 8-bit greyscale disparity image, got {describe_image(value)}")
    if value.ndim == 3:
        colour = value[:, :, :3] if value.shape[2] >= 3 else value[:, :, :1]
        if not (colour == colour[:, :, :1]).all():
            raise DataError(
                f"{path}: expected a greyscale disparity image, got {describe_image(value)} with unequal channels"
            )
        value = colour[:, :, 0]
    valid = value > 0
    disparity = (value.astype(np.float64) / float(scale)).astype(np.float32)
    return disparity, valid
