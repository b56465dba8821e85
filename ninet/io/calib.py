"""Stereo calibration files: Middlebury 2014 / ETH3D ``calib.txt`` and KITTI ``P2``/``P3`` projections.

Middlebury 2014 and ETH3D two-view (``key=value`` lines)::

    cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
    cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
    doffs=131.111          x-difference of the principal points, cx1 - cx0, pixels
    baseline=193.001       millimetres
    width=2964
    height=1988
    ndisp=280
    isint=0                (and vmin, vmax, dyavg, dymax: optional)

KITTI (``KEY: numbers`` lines): the object files (``P0`` … ``P3``, ``R0_rect``, ``Tr_velo_to_cam``,
``Tr_imu_to_velo``) and the raw ``calib_cam_to_cam.txt`` (``P_rect_02``, ``P_rect_03``, ``K_00``,
``calib_time``, …). The fourth column of a rectified projection holds f·t_x, so the baseline is
(P2[0,3] − P3[0,3]) / P2[0,0].

Each file type is read into its own record (every field of the file), and every record gives the one
camera type, :class:`ninet.geometry.Intrinsics` (baseline in metres), through ``.intrinsics``;
:func:`read_intrinsics` reads either format straight into it. Depth is :func:`ninet.geometry.depth_from_disparity`.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ninet.errors import ConfigError, DataError
from ninet.geometry import Intrinsics
from ninet.io.files import LFS_POINTER, describe_start, read_bytes

#: largest image side (and ndisp) accepted, as for PFM headers
_MAX_SIDE = 100_000
_MIDDLEBURY_REQUIRED = ("cam0", "cam1", "doffs", "baseline", "width", "height")
_MIDDLEBURY_KNOWN = (*_MIDDLEBURY_REQUIRED, "ndisp", "vmin", "vmax")
#: KITTI keys of the left (2) and right (3) colour cameras' rectified projections, by file style
_KITTI_KEYS = {"P2": ("P2", "P_rect_02"), "P3": ("P3", "P_rect_03")}


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class MiddleburyCalib:
    """A Middlebury 2014 / ETH3D two-view ``calib.txt``.

    Attributes:
        cam0: (3, 3) float64 intrinsics of the left camera, pixels.
        cam1: (3, 3) float64 intrinsics of the right camera, pixels.
        doffs: x-difference of the principal points (cx1 − cx0), pixels.
        baseline: camera baseline in millimetres, as in the file.
        width, height: image size, pixels.
        ndisp: a conservative bound on the number of disparity levels, or None.
        vmin, vmax: tight bounds on the valid disparities, pixels, or None.
        extra: every other key, as text (``isint``, ``dyavg``, ``dymax``, …).

    Arrays are read-only; equality is identity (``eq=False``: the fields hold arrays).
    """

    cam0: np.ndarray
    cam1: np.ndarray
    doffs: float
    baseline: float
    width: int
    height: int
    ndisp: int | None = None
    vmin: float | None = None
    vmax: float | None = None
    extra: dict[str, str] = field(default_factory=dict)

    @property
    def focal(self) -> float:
        """Focal length of the left camera, cam0[0, 0], pixels."""
        return float(self.cam0[0, 0])

    @property
    def cx(self) -> float:
        """Principal point x of the left camera, cam0[0, 2], pixels."""
        return float(self.cam0[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y of the left camera, cam0[1, 2], pixels."""
        return float(self.cam0[1, 2])

    @property
    def intrinsics(self) -> Intrinsics:
        """The left camera: fx, fy, cx, cy from ``cam0``, the baseline converted from millimetres to
        metres, ``doffs`` as stored, ``size`` (height, width).

        Raises:
            ConfigError: values :class:`~ninet.geometry.Intrinsics` rejects (a focal length or baseline ≤ 0).
        """
        return Intrinsics(
            fx=self.focal,
            fy=float(self.cam0[1, 1]),
            cx=self.cx,
            cy=self.cy,
            baseline=self.baseline / 1000.0,
            doffs=self.doffs,
            size=(self.height, self.width),
        )


@dataclass(frozen=True, eq=False)
class KittiCalib:
    """The rectified stereo projections of a KITTI calibration file.

    Attributes:
        P2: (3, 4) float64 projection of the left colour camera (rectified), pixels.
        P3: (3, 4) float64 projection of the right colour camera (rectified), pixels.
        extra: every other numeric entry by its key: 12 numbers → (3, 4), 9 → (3, 3), others 1-D
            (``P0``, ``P1``, ``R0_rect``, ``Tr_velo_to_cam``, ``K_00``, ``S_rect_02``, …).

    Arrays are read-only; equality is identity (``eq=False``: the fields hold arrays).
    """

    P2: np.ndarray
    P3: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def focal(self) -> float:
        """Focal length, P2[0, 0], pixels."""
        return float(self.P2[0, 0])

    @property
    def cx(self) -> float:
        """Principal point x, P2[0, 2], pixels."""
        return float(self.P2[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, P2[1, 2], pixels."""
        return float(self.P2[1, 2])

    @property
    def baseline(self) -> float:
        """Distance between the colour cameras, (P2[0, 3] − P3[0, 3]) / P2[0, 0], metres (≈ 0.54)."""
        return float((self.P2[0, 3] - self.P3[0, 3]) / self.P2[0, 0])

    @property
    def intrinsics(self) -> Intrinsics:
        """The left colour camera (image_2): fx, fy, cx, cy from ``P2``, the baseline in metres, doffs 0,
        no size (the file does not state it).

        Raises:
            ConfigError: values :class:`~ninet.geometry.Intrinsics` rejects (a baseline ≤ 0).
        """
        return Intrinsics(fx=self.focal, fy=float(self.P2[1, 1]), cx=self.cx, cy=self.cy, baseline=self.baseline)


def _text(path: Path, data: bytes, what: str) -> str:
    if data.startswith(LFS_POINTER) or data.lstrip()[:1] == b"<":
        raise DataError(f"{path}: not a {what}: {describe_start(data)}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a {what} (not UTF-8 text): {describe_start(data)}") from None


def _float(path: Path, key: str, value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise DataError(f"{path}: {key} is not a number: {value[:60]!r}") from None
    if not math.isfinite(number):
        raise DataError(f"{path}: {key} is not a finite number: {value[:60]!r}")
    return number


def _int(path: Path, key: str, value: str) -> int:
    number = _float(path, key, value)
    if not number.is_integer():
        raise DataError(f"{path}: {key} is not an integer: {value[:60]!r}")
    return int(number)


def _positive_int(path: Path, key: str, value: str) -> int:
    number = _int(path, key, value)
    if not 0 < number <= _MAX_SIDE:
        raise DataError(f"{path}: {key} must be a positive integer up to {_MAX_SIDE}, got {number:g}")
    return number


def _matrix3(path: Path, key: str, value: str) -> np.ndarray:
    rows = [row.replace(",", " ").split() for row in value.strip().strip("[]").split(";")]
    if len(rows) != 3 or any(len(row) != 3 for row in rows):
        raise DataError(f"{path}: {key} is not a 3×3 matrix '[a b c; d e f; g h i]': {value[:80]!r}")
    try:
        matrix = np.array([[float(x) for x in row] for row in rows], dtype=np.float64)
    except ValueError:
        raise DataError(f"{path}: {key} has a non-numeric entry: {value[:80]!r}") from None
    if not np.isfinite(matrix).all():
        raise DataError(f"{path}: {key} has a non-finite entry (NaN or inf): {value[:80]!r}")
    return _frozen(matrix)


def _parse_middlebury(path: Path, text: str) -> MiddleburyCalib:
    entries: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        if not sep or not key.strip():
            raise DataError(f"{path}: line {number}: expected 'key=value' (Middlebury calib.txt), got {line[:60]!r}")
        entries[key.strip()] = value.strip()
    missing = [key for key in _MIDDLEBURY_REQUIRED if key not in entries]
    if missing:
        raise DataError(f"{path}: Middlebury/ETH3D calib.txt lacks {', '.join(missing)}")

    def optional(key: str, parse):
        return parse(path, key, entries[key]) if key in entries else None

    return MiddleburyCalib(
        cam0=_matrix3(path, "cam0", entries["cam0"]),
        cam1=_matrix3(path, "cam1", entries["cam1"]),
        doffs=_float(path, "doffs", entries["doffs"]),
        baseline=_float(path, "baseline", entries["baseline"]),
        width=_positive_int(path, "width", entries["width"]),
        height=_positive_int(path, "height", entries["height"]),
        ndisp=optional("ndisp", _positive_int),
        vmin=optional("vmin", _float),
        vmax=optional("vmax", _float),
        extra={key: value for key, value in entries.items() if key not in _MIDDLEBURY_KNOWN},
    )


def read_middlebury_calib(path: str | os.PathLike) -> MiddleburyCalib:
    """Read a Middlebury 2014 or ETH3D two-view ``calib.txt``.

    Args:
        path: the ``calib.txt`` (``cam0=[f 0 cx; 0 f cy; 0 0 1]``, ``cam1=…``, ``doffs=``,
            ``baseline=`` (mm), ``width=``, ``height=``, optional ``ndisp=``, ``vmin=``, ``vmax=`` and others).

    Returns:
        The :class:`MiddleburyCalib`; keys other than the named fields land in ``extra`` as text.

    Raises:
        DataError: one line starting with the path: missing/empty/binary file, a line that is not
        ``key=value``, a missing required key (named), a matrix that is not 3×3, a non-numeric value.
    """
    path, data = read_bytes(path, "Middlebury calib.txt")
    return _parse_middlebury(path, _text(path, data, "Middlebury/ETH3D calib.txt"))


def _parse_kitti(path: Path, text: str) -> KittiCalib:
    entries: dict[str, np.ndarray] = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise DataError(f"{path}: line {number}: expected 'KEY: numbers' (KITTI calibration), got {line[:60]!r}")
        try:
            numbers = np.array([float(x) for x in value.split()], dtype=np.float64)
        except ValueError:
            continue  # text entries such as "calib_time: 09-Jan-2012 13:57:47"
        if numbers.size == 12:
            numbers = numbers.reshape(3, 4)
        elif numbers.size == 9:
            numbers = numbers.reshape(3, 3)
        entries[key.strip()] = _frozen(numbers)

    projections = {}
    for name, keys in _KITTI_KEYS.items():
        key = next((k for k in keys if k in entries), None)
        if key is None:
            raise DataError(f"{path}: KITTI calibration lacks {name} (looked for {' or '.join(keys)})")
        if entries[key].shape != (3, 4):
            raise DataError(f"{path}: {key} must hold 12 numbers (a 3×4 projection), got {entries[key].size}")
        if not np.isfinite(entries[key]).all():
            raise DataError(f"{path}: {key} has a non-finite entry (NaN or inf)")
        if entries[key][0, 0] <= 0:
            raise DataError(f"{path}: {key} has a focal length of {entries[key][0, 0]:g}, expected a positive one")
        projections[name] = entries.pop(key)
    return KittiCalib(P2=projections["P2"], P3=projections["P3"], extra=entries)


def read_kitti_calib(path: str | os.PathLike) -> KittiCalib:
    """Read a KITTI calibration file: object style (``P2:``, ``P3:``) or raw ``calib_cam_to_cam.txt`` (``P_rect_02:``).

    Args:
        path: a text file of ``KEY: numbers`` lines.

    Returns:
        The :class:`KittiCalib`: P2 and P3 (3, 4) in pixels, every other numeric entry in ``extra``
        (text entries such as ``calib_time`` are skipped).

    Raises:
        DataError: one line starting with the path: missing/empty/binary file, a line that is not
        ``KEY: …``, P2 or P3 missing (named) or not 12 numbers.
    """
    path, data = read_bytes(path, "KITTI calibration")
    return _parse_kitti(path, _text(path, data, "KITTI calibration file"))


def read_calib(path: str | os.PathLike) -> MiddleburyCalib | KittiCalib:
    """Read a calibration file, recognised by its content.

    A line starting ``cam0=`` → :func:`read_middlebury_calib`; a line starting ``P2:`` or
    ``P_rect_02:`` → :func:`read_kitti_calib`.

    Args:
        path: a Middlebury 2014 / ETH3D ``calib.txt`` or a KITTI calibration file.

    Returns:
        A :class:`MiddleburyCalib` or a :class:`KittiCalib`.

    Raises:
        DataError: one line starting with the path: unreadable file, or neither format recognised.
    """
    path, data = read_bytes(path, "calibration")
    text = _text(path, data, "calibration file")
    lines = text.splitlines()  # the parsers' own line splitting (which also breaks at \v, \f, \x1c…)
    if any(re.match(r"\s*cam0\s*=", line) for line in lines):
        return _parse_middlebury(path, text)
    if any(re.match(r"\s*(P2|P_rect_02)\s*:", line) for line in lines):
        return _parse_kitti(path, text)
    raise DataError(
        f"{path}: not a recognised calibration file: no 'cam0=' line (Middlebury/ETH3D calib.txt) "
        f"and no 'P2:' or 'P_rect_02:' line (KITTI); starts with {text[:40]!r}"
    )


def read_intrinsics(path: str | os.PathLike) -> Intrinsics:
    """The left camera of a calibration file (either format, as :func:`read_calib` recognises it).

    Args:
        path: a Middlebury 2014 / ETH3D ``calib.txt`` or a KITTI calibration file.

    Returns:
        Its :class:`~ninet.geometry.Intrinsics` (``.intrinsics`` of the record): pixels, baseline in metres.

    Raises:
        DataError: one line starting with the path: whatever :func:`read_calib` rejects, or values
        that cannot describe a camera (a focal length or baseline ≤ 0).
    """
    calib = read_calib(path)
    try:
        return calib.intrinsics
    except ConfigError as error:
        raise DataError(f"{path}: {error}") from None
