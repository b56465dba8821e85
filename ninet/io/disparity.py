"""One entry point for ground-truth disparity files, chosen by extension: ``.pfm``, ``.png`` (KITTI), ``.npy``."""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from tokenize import TokenError

import numpy as np

from ninet.errors import DataError
from ninet.io._files import describe_start, read_bytes
from ninet.io.disparity_png import read_kitti_disparity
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
        disparity = _read_npy(path)
        valid = np.isfinite(disparity) & (disparity > 0)
    else:
        raise DataError(
            f"{path}: unsupported disparity file extension {path.suffix or '(none)'!r}; "
            f"supported: {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    disparity[~valid] = 0.0
    return disparity, valid


def _read_npy(path: Path) -> np.ndarray:
    """A 2-D float ``.npy`` as float32 (H, W); the header's size is checked against the file before loading."""
    path, data = read_bytes(path, ".npy disparity")
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran_order, dtype = read_header(stream)
    except (ValueError, SyntaxError, TokenError, RecursionError, EOFError) as error:  # numpy's header parser's errors
        if not data.startswith(b"\x93NUMPY"):
            raise DataError(f"{path}: not a NumPy .npy file: {describe_start(data)}") from None
        raise DataError(f"{path}: bad .npy header: {error}") from None
    if dtype.hasobject or dtype.kind != "f" or dtype.fields is not None:
        raise DataError(f"{path}: expected a 2-D float disparity array, got dtype {dtype} with shape {shape}")
    if len(shape) != 2:
        raise DataError(f"{path}: expected a 2-D float disparity array (H, W), got shape {shape}")
    expected = math.prod(shape) * dtype.itemsize
    available = len(data) - stream.tell()
    if available < expected:
        raise DataError(
            f"{path}: truncated .npy: header declares {'×'.join(map(str, shape))} {dtype} ({expected} bytes) "
            f"but only {available} bytes follow"
        )
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise DataError(f"{path}: cannot load the .npy array: {error}") from None
    return np.ascontiguousarray(array, dtype=np.float32)
