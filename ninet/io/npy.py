"""NumPy ``.npy`` maps: read with the header checked before anything is loaded, written atomically.

A ``.npy`` header declares the dtype and shape; :func:`read_npy` checks both against what the caller
expects (a float (H, W) or (H, W, C) map) and the declared size against the file's length before
``np.load`` allocates, and never unpickles (object arrays are refused by their header).
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path
from tokenize import TokenError

import numpy as np

from ninet.errors import DataError
from ninet.io.files import describe_start, read_bytes, write_bytes


def map_problem(what: str, dtype: np.dtype, shape: tuple[int, ...], channels: int | None = None) -> str | None:
    """Why an array of ``dtype`` and ``shape`` is not a float ``what`` map, or None when it is one.

    Args:
        what: the map's name in the message ("disparity", "normals", …).
        dtype, shape: as declared (a ``.npy`` header) or as read (a PFM).
        channels: None for an (H, W) map, C for (H, W, C).

    Returns:
        The message after the path (``"expected a 2-D float disparity array (H, W), got shape (4,)"``), or None.
    """
    ndim = 2 if channels is None else 3
    layout = "(H, W)" if channels is None else f"(H, W, {channels})"
    if dtype.hasobject or dtype.kind != "f" or dtype.fields is not None:
        return f"expected a {ndim}-D float {what} array, got dtype {dtype} with shape {shape}"
    if len(shape) != ndim or (channels is not None and shape[2] != channels):
        return f"expected a {ndim}-D float {what} array {layout}, got shape {shape}"
    return None


def read_npy(path: str | os.PathLike, what: str, channels: int | None = None) -> np.ndarray:
    """Read a float map from a ``.npy`` file, its header checked first.

    Args:
        path: the ``.npy`` file (version 1.0, 2.0 or 3.0; C or Fortran order; any byte order).
        what: the map's name in messages ("disparity", "normals", "confidence").
        channels: None for an (H, W) map, C for an (H, W, C) one.

    Returns:
        float32 (H, W) or (H, W, C), C-contiguous, native byte order; values as stored (NaN kept; a
        float64 beyond float32's range becomes ±inf).

    Raises:
        DataError: one line starting with the path: missing, empty or not a ``.npy`` file (an HTML page
        or Git LFS pointer is named as such), a header that does not parse, a dtype other than a
        plain float (object / pickled, integer, structured), another shape, or a file shorter than its
        header declares (checked before allocating).
    """
    path, data = read_bytes(path, f".npy {what}")
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _fortran_order, dtype = read_header(stream)
    except (ValueError, SyntaxError, TokenError, RecursionError, EOFError) as error:  # numpy's header parser's errors
        if not data.startswith(b"\x93NUMPY"):
            raise DataError(f"{path}: not a NumPy .npy file: {describe_start(data)}") from None
        raise DataError(f"{path}: bad .npy header: {error}") from None
    problem = map_problem(what, dtype, shape, channels)
    if problem:
        raise DataError(f"{path}: {problem}")
    expected = math.prod(shape) * dtype.itemsize
    available = len(data) - stream.tell()
    if available < expected:
        raise DataError(
            f"{path}: truncated .npy: header declares shape {shape} {dtype} ({expected} bytes) "
            f"but only {available} bytes follow"
        )
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise DataError(f"{path}: cannot load the .npy array: {error}") from None
    with np.errstate(over="ignore"):  # float64 beyond float32's range becomes ±inf
        return np.ascontiguousarray(array, dtype=np.float32)


def write_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    """Write ``array`` as ``.npy`` (``np.save``'s bytes, no pickling), atomically; returns the path.

    Raises:
        DataError: the file cannot be written; ValueError from ``np.save`` for an object array.
    """
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return write_bytes(path, buffer.getvalue())
