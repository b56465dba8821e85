"""An independent photometric check of a ground truth: the right view warped by it matches the left.

Reads nothing through ``ninet``: the caller passes images decoded with OpenCV and a disparity map
decoded with NumPy, so a loader's disparity is judged against the pixels, not against itself.
"""

from __future__ import annotations

import numpy as np


def warp_error(left: np.ndarray, right: np.ndarray, disparity: np.ndarray, valid: np.ndarray, shift: float = 0.0) -> float:
    """Mean absolute grey-level difference between ``left`` and ``right`` sampled at ``x − (d + shift)``.

    Args:
        left, right: (H, W) or (H, W, C) images, any numeric type.
        disparity: (H, W) left-view disparity, pixels.
        valid: (H, W) bool, the pixels to compare (those landing outside the right view for any shift
            in ±3 px are left out, so errors for different shifts cover the same pixels).
        shift: added to the disparity, pixels.
    """
    grey = lambda image: image.astype(np.float64).mean(-1) if image.ndim == 3 else image.astype(np.float64)  # noqa: E731
    left, right = grey(left), grey(right)
    h, w = left.shape
    cols = np.arange(w, dtype=np.float64)[None, :].repeat(h, 0)
    source = cols - (disparity + shift)
    inside = valid & (cols - disparity - 3 >= 0) & (cols - disparity + 3 <= w - 1)
    x0 = np.clip(np.floor(source), 0, w - 2).astype(np.int64)
    t = np.clip(source - x0, 0.0, 1.0)
    rows = np.arange(h)[:, None].repeat(w, 1)
    sampled = (1 - t) * right[rows, x0] + t * right[rows, x0 + 1]
    return float(np.abs(sampled - left)[inside].mean())


def read_pfm_numpy(path) -> np.ndarray:
    """A one-channel PFM (``Pf``) as (H, W) float32, top row first, decoded with NumPy alone."""
    data = open(path, "rb").read()
    lines, offset = [], 0
    while len(lines) < 3:
        end = data.index(b"\n", offset)
        lines.append(data[offset:end].decode("ascii").strip())
        offset = end + 1
    assert lines[0] == "Pf"
    width, height = (int(v) for v in lines[1].split())
    scale = float(lines[2])
    values = np.frombuffer(data, "<f4" if scale < 0 else ">f4", width * height, offset)
    return np.flipud(values.reshape(height, width)).astype(np.float32)
