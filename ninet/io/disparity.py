"""One entry point for ground-truth disparity files, chosen by extension: ``.pfm``, ``.png`` (KITTI), ``.npy``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ninet.errors import DataError
from ninet.io.disparity_png import read_kitti_disparity
from ninet.io.npy import read_npy
from ninet.io.pfm import read_pfm

SUPPORTED_EXTENSIONS = (".pfm", ".png", ".npy")


def read_disparity(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a disparity map and its validity mask; the format follows the extension.

    ========  ==============================================  ===========================
    ``.pfm``  :func:`~ninet.io.pfm.read_pfm`; a 3-channel     valid = finite
              PFM gives its first channel
    ``.png``  :func:`~ninet.io.disparity_png.read_kitti_      valid = stored value > 0
              disparity` (KITTI 16-bit, value / 256)
    ``.npy``  a 2-D float array (``np.load``,                 valid = finite and > 0
              ``allow_pickle=False``)
    ========  ==============================================  ===========================

    In every format invalid pixels hold 0.0, so the disparity is finite everywhere.

    Args:
        path: a ``.pfm``, ``.png`` or ``.npy`` file (extension case-insensitive).

    Returns:
        ``(disparity, valid)``: disparity float32 (H, W), C-contiguous, pixels, 0.0 where invalid;
        valid bool (H, W).

    Raises:
        DataError: one line starting with the path: an unsupported extension (lists the supported
        ones), or whatever the format's reader rejects; for ``.npy`` also a file that is not a
        NumPy array, a truncated one, a pickled/object array, or one that is not 2-D float.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".pfm":
        disparity = read_pfm(path)
        if disparity.ndim == 3:
            disparity = np.ascontiguousarray(disparity[:, :, 0])
        valid = np.isfinite(disparity)
    elif suffix == ".png":
        return read_kitti_disparity(path)
    elif suffix == ".npy":
        disparity = read_npy(path, "disparity")
        valid = np.isfinite(disparity) & (disparity > 0)
    else:
        raise DataError(
            f"{path}: unsupported disparity file extension {path.suffix or '(none)'!r}; "
            f"supported: {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    disparity[~valid] = 0.0
    return disparity, valid
