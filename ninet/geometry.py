"""Stereo geometry as small functional ops: disparity → depth → points, disparity-space → camera normals.

Conventions: the left rectified camera's frame, X right, Y down, Z forward (metres); pixel (x, y) is
column x, row y, with (0, 0) the centre of the top-left pixel. Invalid input (non-finite disparity,
d + doffs ≤ 0, a degenerate normal) gives NaN, never ±inf, so ``np.isfinite`` is the one validity test.
:func:`depth_from_disparity` is the project's one depth formula, Z = fx · baseline / (d + doffs), in metres;
calibration files are read into :class:`Intrinsics` by :mod:`ninet.io.calib` (baselines converted to metres).

Example:
    >>> intr = Intrinsics.from_values(fx=100.0, fy=100.0, cx=0.5, cy=0.5, baseline=0.1)
    >>> depth_from_disparity(np.array([[10.0, 20.0], [0.0, np.nan]]), intr).tolist()
    [[1.0, 0.5], [nan, nan]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ninet.errors import ConfigError, ShapeError

#: the smallest normal float32: the floor of a normal's length, so a zero vector stays zero
_TINY = float(np.finfo(np.float32).tiny)
#: the fields of :class:`Intrinsics` given as numbers (:func:`resolve_intrinsics`' options)
_OVERRIDES = ("fx", "fy", "cx", "cy", "baseline", "doffs")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the left rectified camera and the stereo baseline.

    Attributes:
        fx, fy: focal lengths, pixels (> 0).
        cx, cy: principal point, pixels.
        baseline: distance between the two cameras' centres, metres (> 0).
        doffs: x-difference of the principal points (cx_right − cx_left), pixels; depth is
            fx · baseline / (d + doffs). 0 for KITTI and most rectified pairs.
        size: (height, width) of the images these values are for, pixels, or None when the source
            does not say (a Middlebury / ETH3D ``calib.txt`` does; KITTI files and explicit values do not).

    Raises:
        ConfigError: a non-finite value, fx, fy or baseline ≤ 0, or a size that is not two positive
        integers (names the field).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    doffs: float = 0.0
    size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name in _OVERRIDES:
            value = getattr(self, name)
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"intrinsics: {name} must be a number, got {value!r}") from None
            if not math.isfinite(number):
                raise ConfigError(f"intrinsics: {name} must be finite, got {value!r}")
            if name in ("fx", "fy", "baseline") and number <= 0:
                unit = "metres" if name == "baseline" else "pixels"
                raise ConfigError(f"intrinsics: {name} must be > 0 ({unit}), got {value!r}")
            object.__setattr__(self, name, number)
        if self.size is not None:
            size = tuple(self.size)
            if len(size) != 2 or not all(isinstance(n, (int, np.integer)) and n > 0 for n in size):
                raise ConfigError(f"intrinsics: size must be (height, width), two positive integers, got {self.size!r}")
            object.__setattr__(self, "size", (int(size[0]), int(size[1])))

    @classmethod
    def from_values(
        cls,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        baseline: float,
        doffs: float = 0.0,
        size: tuple[int, int] | None = None,
    ) -> Intrinsics:
        """Intrinsics from numbers: focal lengths and principal point in pixels, baseline in metres."""
        return cls(fx=fx, fy=fy, cx=cx, cy=cy, baseline=baseline, doffs=doffs, size=size)


def resolve_intrinsics(
    calib: Intrinsics | None,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    baseline: float | None = None,
    doffs: float | None = None,
    *,
    calib_name: str = "--calib",
) -> Intrinsics:
    """The camera from a calibration file's intrinsics or from explicit values (``ninet pointcloud``'s options).

    One source or the other, never a mix: a value given beside a calibration would silently
    replace the file's, so it is refused.

    Args:
        calib: what :func:`ninet.io.calib.read_intrinsics` read from ``--calib``, or None.
        fx, fy, cx, cy: pixels; baseline: metres; doffs: pixels; all None with ``calib``. Without
            ``calib``, fx, cx, cy and baseline are required, fy defaults to fx and doffs to 0.
        calib_name: the calibration file, for the message.

    Returns:
        ``calib`` itself, or the :class:`Intrinsics` of the values (``size`` None).

    Raises:
        ConfigError: ``calib`` and a value together (names the file and the options), neither
        ``calib`` nor all required values (names the missing options), or a value
        :class:`Intrinsics` rejects.
    """
    explicit = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "baseline": baseline, "doffs": doffs}
    given = {key: value for key, value in explicit.items() if value is not None}
    if calib is not None:
        if given:
            options = " ".join(f"--{key}" for key in given)
            raise ConfigError(
                f"{calib_name}: give the camera either as --calib or as --fx --fy --cx --cy --baseline --doffs, "
                f"not both (got --calib and {options})"
            )
        return calib
    missing = [f"--{key}" for key in ("fx", "cx", "cy", "baseline") if explicit[key] is None]
    if missing:
        raise ConfigError(
            f"no camera: give --calib (KITTI / Middlebury / ETH3D calibration file) or all of "
            f"--fx --cx --cy --baseline (missing {' '.join(missing)})"
        )
    return Intrinsics(**{"fy": fx, **given})


def _map(name: str, array, channels: int | None = None) -> np.ndarray:
    """``array`` as float64 (H, W) or (H, W, channels); ShapeError naming ``name`` otherwise."""
    array = np.asarray(array)
    expected = "(H, W)" if channels is None else f"(H, W, {channels})"
    ndim = 2 if channels is None else 3
    if array.ndim != ndim or (channels is not None and array.shape[2] != channels):
        raise ShapeError(f"{name}: expected shape {expected}, got {array.shape}")
    if array.dtype.kind not in "biuf":
        raise ShapeError(f"{name}: expected real numbers, got dtype {array.dtype}")
    return array.astype(np.float64, copy=False)


def depth_from_disparity(disparity: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Depth Z = fx · baseline / (d + doffs).

    Args:
        disparity: (H, W) left-view disparity, pixels, at the resolution of ``intr``.
        intr: the camera; baseline in metres.

    Returns:
        (H, W) float64 depth, metres; NaN where d is not finite or d + doffs ≤ 0 (no finite depth),
        never ±inf.

    Raises:
        ShapeError: ``disparity`` is not a real (H, W) array.
    """
    d = _map("disparity", disparity)
    denominator = d + intr.doffs
    ok = np.isfinite(denominator) & (denominator > 0)
    depth = np.full(d.shape, np.nan)
    with np.errstate(over="ignore"):
        np.divide(intr.fx * intr.baseline, denominator, out=depth, where=ok)
    depth[~np.isfinite(depth)] = np.nan  # overflow for a denormal denominator
    return depth


def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(x, y)``, each (H, W) float64: x the column, y the row."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    return xs, ys


def points_from_depth(depth: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Back-project a depth map: X = (x − cx) · Z / fx, Y = (y − cy) · Z / fy, Z.

    Args:
        depth: (H, W) depth Z, metres.
        intr: the camera (only fx, fy, cx, cy are used).

    Returns:
        (H, W, 3) float64 points (X, Y, Z) in the camera frame (X right, Y down, Z forward), metres;
        NaN rows where the depth is not finite.

    Raises:
        ShapeError: ``depth`` is not a real (H, W) array.
    """
    z = _map("depth", depth).copy()
    z[~np.isfinite(z)] = np.nan
    xs, ys = pixel_grid(*z.shape)
    return np.stack(((xs - intr.cx) * z / intr.fx, (ys - intr.cy) * z / intr.fy, z), axis=-1)


def points_from_disparity(disparity: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """:func:`points_from_depth` of :func:`depth_from_disparity`: (H, W) pixels → (H, W, 3) metres, NaN where invalid."""
    return points_from_depth(depth_from_disparity(disparity, intr), intr)


def rescale_normals(normals, gain_from: float, gain_to: float, axis: int = -1):
    """Disparity-space normals of one kernel gain → another (§5): normalise(k·n1, k·n2, n3), k = gain_to / gain_from.

    A normal of gain g is n ∝ (−g·∂d/∂x, −g·∂d/∂y, 1): g = 1 for a true derivative (Scharr ÷ 32, the
    datasets' and predictions' normals), 32 for the authors' unnormalised Scharr kernel
    (``NINetConfig.normal_gain``). The conversion is exact: both describe the same disparity gradient.

    Args:
        normals: a NumPy array or a torch tensor with the 3 components along ``axis`` (any positive
            length, n3 > 0), e.g. (H, W, 3) with ``axis=-1`` or (B, 3, H, W) with ``axis=1``.
        gain_from, gain_to: the gains (> 0).

    Returns:
        The same type and shape, unit length (a zero vector stays zero); ``normals`` itself when the
        gains are equal.

    Raises:
        ConfigError: a gain that is not a positive finite number.
        ShapeError: ``axis`` does not have 3 entries.

    Example:
        >>> rescale_normals(np.array([-0.6, 0.0, 0.8]), 32.0, 1.0).round(4).tolist()  # ∂d/∂x = 0.75/32
        [-0.0234, 0.0, 0.9997]
    """
    for name, gain in (("gain_from", gain_from), ("gain_to", gain_to)):
        if not (isinstance(gain, (int, float)) and math.isfinite(gain) and gain > 0):
            raise ConfigError(f"{name} must be a positive finite number, got {gain!r}")
    if normals.shape[axis] != 3:
        raise ShapeError(f"normals: expected 3 components along axis {axis}, got shape {tuple(normals.shape)}")
    if gain_from == gain_to:
        return normals
    k = gain_to / gain_from
    shape = [1] * normals.ndim
    shape[axis] = 3
    if isinstance(normals, np.ndarray):
        n = normals * np.reshape([k, k, 1.0], shape)
        return n / np.maximum(np.linalg.norm(n, axis=axis, keepdims=True), _TINY)
    n = normals * normals.new_tensor([k, k, 1.0]).view(shape)  # a torch tensor
    return n / n.norm(dim=axis, keepdim=True).clamp_min(_TINY)


def camera_normals_from_disparity_normals(
    normals_d: np.ndarray, disparity: np.ndarray, intr: Intrinsics, gain: float = 1.0
) -> np.ndarray:
    """Convert disparity-space normals (spec §5) to metric camera-frame unit normals.

    Derivation. A 3-D plane n·P = k seen by the rectified pair, with P = Z·((x − cx)/fx,
    (y − cy)/fy, 1) and D = d + doffs = fx·B/Z: dividing the plane equation by Z gives
    n_x (x − cx)/fx + n_y (y − cy)/fy + n_z = k/Z = k·D/(fx·B), so D is affine in (x, y) and the
    disparity is the plane d = a·x + b·y + c with

        a = B·n_x / k,    b = B·n_y·fx / (k·fy),    c + doffs = (fx·B/k)·n_z − a·cx − b·cy.

    Inverting (all three components share the factor k/(B·fx), dropped by normalising):

        n ∝ (fx·a, fy·b, c + doffs + a·cx + b·cy),

    and with the offset at pixel (x, y) of disparity d, c = d − a·x − b·y:

        n ∝ (fx·a, fy·b, D − a·(x − cx) − b·(y − cy)).

    For this vector n·P = Z·D > 0, so the normal facing the camera (n·P < 0) is its negative.
    A disparity-space normal of kernel gain g (:func:`rescale_normals`) is n_d = (n1, n2, n3) ∝
    (−g·a, −g·b, 1), i.e. a = −n1/(g·n3), b = −n2/(g·n3); multiplying by g·n3 > 0 (no division):

        n_cam = normalise(fx·n1, fy·n2, −g·n3·D − n1·(x − cx) − n2·(y − cy)).

    A fronto-parallel plane (n_d = (0, 0, 1)) gives (0, 0, −1). n_d must be the normal of this
    disparity map's resolution; its length does not matter.

    Args:
        normals_d: (H, W, 3) disparity-space normals (any positive length), n3 > 0.
        disparity: (H, W) disparity, pixels, at the resolution of ``intr``.
        intr: the camera.
        gain: the kernel gain g of ``normals_d``: 1 for a true derivative (the datasets' ground truth and
            every :class:`~ninet.io.prediction.Prediction`), ``NINetConfig.normal_gain`` for a network's raw normals.

    Returns:
        (H, W, 3) float64 unit normals in the camera frame (X right, Y down, Z forward), oriented
        towards the camera (n·P < 0); NaN where the disparity has no finite depth (d not finite or
        d + doffs ≤ 0) or the normal is not finite, has n3 ≤ 0 or is degenerate.

    Raises:
        ShapeError: shapes other than (H, W, 3) and (H, W), or H, W that differ.

    Example:
        >>> intr = Intrinsics.from_values(500.0, 500.0, 1.0, 1.0, 0.1)
        >>> n = camera_normals_from_disparity_normals(np.tile([0.0, 0.0, 1.0], (2, 2, 1)), np.full((2, 2), 5.0), intr)
        >>> n[0, 0].tolist()
        [0.0, 0.0, -1.0]
    """
    if not (isinstance(gain, (int, float)) and math.isfinite(gain) and gain > 0):
        raise ConfigError(f"gain must be a positive finite number, got {gain!r}")
    nd = _map("normals_d", normals_d, channels=3)
    d = _map("disparity", disparity)
    if nd.shape[:2] != d.shape:
        raise ShapeError(f"normals_d: expected shape {(*d.shape, 3)} to match disparity {d.shape}, got {nd.shape}")
    xs, ys = pixel_grid(*d.shape)
    big_d = d + intr.doffs
    n1, n2, n3 = nd[..., 0], nd[..., 1], nd[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        n_z = -gain * n3 * big_d - n1 * (xs - intr.cx) - n2 * (ys - intr.cy)
        n = np.stack((intr.fx * n1, intr.fy * n2, n_z), axis=-1)
        length = np.linalg.norm(n, axis=-1)
        ok = np.isfinite(big_d) & (big_d > 0) & np.isfinite(nd).all(axis=-1) & (n3 > 0)
        ok &= np.isfinite(length) & (length > 0)
    out = np.full(n.shape, np.nan)
    out[ok] = n[ok] / length[ok, None]
    return out
