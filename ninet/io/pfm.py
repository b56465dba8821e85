"""PFM (Portable Float Map): the float disparity format of Scene Flow and Middlebury 2014.

A PFM file is a text header and raw float32 rows, stored bottom-up::

    Pf            magic: "Pf" one channel, "PF" three channels
    960 540       width height (one line or two; extra spaces tolerated)
    -1.0          scale: negative = little-endian, positive = big-endian (|scale| is not applied)
    <W·H·C float32, last image row first>

OpenCV 5.1's reader rejects the FlyingThings3D header (``Pf \\n960 540 \\n-1.0\\n``: a space
before each newline), hence this module. :func:`read_pfm` checks the declared size against the
real file size before it builds any array.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from ninet.errors import DataError, ShapeError
from ninet.io.files import describe_start, preview, read_bytes, write_bytes

#: largest width or height accepted in a header, in pixels
MAX_SIDE = 100_000
#: a valid header is a few dozen bytes; past this many the file is not a PFM
_HEADER_LIMIT = 256
_WHITESPACE = b" \t\r\n"
_INTEGER = re.compile(rb"[+-]?[0-9]+")


def _header(path: Path, data: bytes) -> tuple[int, int, int, str, int]:
    """Parse the header: ``(height, width, channels, numpy byte-order dtype, payload offset)``."""
    magic = data[:2]
    if magic not in (b"PF", b"Pf") or len(data) < 3 or data[2:3] not in (b" ", b"\t", b"\r", b"\n"):
        found = f"starts with {preview(data)}" if magic in (b"PF", b"Pf") else describe_start(data)
        raise DataError(f"{path}: not a PFM file (expected 'PF' or 'Pf' then a newline): {found}")
    channels = 3 if magic == b"PF" else 1

    tokens: list[bytes] = []
    pos = 2
    end = min(len(data), _HEADER_LIMIT)  # never scan a large binary file byte by byte
    while len(tokens) < 3:
        while pos < end and data[pos] in _WHITESPACE:
            pos += 1
        start = pos
        while pos < end and data[pos] not in _WHITESPACE:
            pos += 1
        if pos == end < len(data):
            raise DataError(f"{path}: garbled PFM header: no 'width height scale' in the first {_HEADER_LIMIT} bytes")
        if start == pos:
            missing = ["the width, height and scale", "the height and scale", "the scale"][len(tokens)]
            raise DataError(f"{path}: truncated PFM header: the file ends before {missing}")
        token = data[start:pos]
        tokens.append(token)
        if len(tokens) < 3:  # say what is wrong with the width before looking for more
            _side(path, "width" if len(tokens) == 1 else "height", token)

    width, height = (_side(path, name, token) for name, token in zip(("width", "height"), tokens[:2]))
    scale = _scale(path, tokens[2])
    # End of header: spaces/tabs/CR then one newline. A FlyingThings3D line is "-1.0 \n".
    while pos < end and data[pos] in b" \t\r":
        pos += 1
    if pos < len(data) and data[pos] == ord("\n"):
        pos += 1
    return height, width, channels, "<f4" if scale < 0 else ">f4", pos


def _side(path: Path, name: str, token: bytes) -> int:
    if not _INTEGER.fullmatch(token):
        raise DataError(f"{path}: bad PFM header: non-numeric {name} {token.decode('ascii', 'replace')!r}")
    value = int(token)
    if value <= 0:
        raise DataError(f"{path}: bad PFM header: {name} must be positive, the header says {value}")
    if value > MAX_SIDE:
        raise DataError(f"{path}: bad PFM header: {name} {value} exceeds the {MAX_SIDE}-pixel limit")
    return value


def _scale(path: Path, token: bytes) -> float:
    text = token.decode("ascii", "replace")
    try:
        scale = float(text)
    except ValueError:
        raise DataError(f"{path}: bad PFM header: non-numeric scale {text!r}") from None
    if scale == 0 or not math.isfinite(scale):
        raise DataError(
            f"{path}: bad PFM header: scale must be a nonzero finite number "
            f"(negative = little-endian, positive = big-endian), the header says {text!r}"
        )
    return scale


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM file.

    Args:
        path: a ``.pfm`` file, ``Pf`` (one channel) or ``PF`` (three channels), either byte order.

    Returns:
        float32, C-contiguous, shape (H, W) for ``Pf`` or (H, W, 3) for ``PF``, rows top-down
        (row 0 is the top of the image; the file stores the bottom row first). Values exactly as
        stored, NaN and inf included: the header's |scale| is not applied. For disparity files the
        unit is pixels.

    Raises:
        DataError: one line starting with the path: missing file, directory, empty file, wrong
        magic (says what the file looks like: HTML page, Git LFS pointer, PNG, …), non-numeric,
        non-positive or huge (> 100000) width or height, zero or non-finite scale, or a payload
        shorter or longer than the header declares.
    """
    path, data = read_bytes(path, "PFM")
    height, width, channels, dtype, offset = _header(path, data)
    expected = height * width * channels * 4
    available = len(data) - offset
    if available < expected:
        raise DataError(
            f"{path}: truncated PFM: header declares {width}×{height}×{channels} float32 ({expected} bytes) "
            f"but only {available} bytes follow"
        )
    if available > expected:
        raise DataError(
            f"{path}: bad PFM: header declares {width}×{height}×{channels} float32 ({expected} bytes) "
            f"but {available} bytes follow ({available - expected} extra)"
        )
    stored = np.frombuffer(data, dtype=dtype, count=height * width * channels, offset=offset)
    shape = (height, width) if channels == 1 else (height, width, 3)
    out = np.empty(shape, dtype=np.float32)
    out[...] = stored.reshape(shape)[::-1]  # bottom-up → top-down; byte swap to native, bits kept
    return out


def write_pfm(path: str | os.PathLike, array: np.ndarray, little_endian: bool = True) -> Path:
    """Write a PFM file that :func:`read_pfm` reads back bit-for-bit (NaN and inf included).

    Args:
        path: destination file; parent folders are created.
        array: (H, W) or (H, W, 1) → ``Pf``, (H, W, 3) → ``PF``; rows top-down; real numbers,
            cast to float32 (float32 input is stored unchanged). Units as given (pixels for disparity).
        little_endian: write scale -1.0 and little-endian floats (the common case); False writes
            scale 1.0 and big-endian floats.

    Returns:
        The path written.

    Raises:
        ShapeError: ``array`` is not (H, W), (H, W, 1) or (H, W, 3) with H, W ≥ 1, or is not real-valued.
        DataError: the file cannot be written.
    """
    array = np.asarray(array)
    if array.dtype.kind not in "biuf":
        raise ShapeError(f"array: expected real numbers (float32), got dtype {array.dtype}")
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] != 3) or 0 in array.shape:
        raise ShapeError(f"array: expected shape (H, W) or (H, W, 3) with H, W ≥ 1, got {array.shape}")
    height, width = array.shape[:2]
    magic = "Pf" if array.ndim == 2 else "PF"
    header = f"{magic}\n{width} {height}\n{-1.0 if little_endian else 1.0}\n".encode("ascii")
    payload = np.ascontiguousarray(array[::-1], dtype="<f4" if little_endian else ">f4")
    return write_bytes(path, header + payload.tobytes())
