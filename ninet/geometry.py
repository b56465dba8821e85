"""Stereo geometry as small functional ops: disparity → depth → points, disparity-space → camera normals.

Conventions: the left rectified camera's frame, X right, Y down, Z forward (metres); pixel (x, y) is
column x, row y, with (0, 0) the centre of the top-left pixel. Invalid input (non-finite disparity,
d + doffs ≤ 0, a degenerate normal) gives NaN, never ±inf, so ``np.isfinite`` is the one validity test.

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
from ninet.io.calib import KittiCalib, MiddleburyCalib


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the left rectified camera and the stereo baseline.

    Attributes:
        fx, fy: focal lengths, pixels (> 0).
        cx, cy: principal point, pixels.
        baseline: distance between the two cameras' centres, metres (> 0).
        doffs: x-difference of the principal points (cx_right − cx_left), pixels; depth is
            fx · baseline / (d + doffs). 0 for KITTI and most rectified pairs.

    Raises:
        ConfigError: a non-finite value, or fx, fy or baseline ≤ 0 (names the field).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    doffs: float = 0.0

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline", "doffs"):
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

    @classmethod
    def from_values(cls, fx: float, fy: float, cx: float, cy: float, baseline: float, doffs: float = 0.0) -> Intrinsics:
        """Intrinsics from numbers: focal lengths and principal point in pixels, baseline in metres."""
        return cls(fx=fx, fy=fy, cx=cx, cy=cy, baseline=baseline, doffs=doffs)

    @classmethod
    def from_calib(cls, calib: MiddleburyCalib | KittiCalib) -> Intrinsics:
        """Intrinsics of a calibration file's left camera (:func:`ninet.io.calib.read_calib`).

        Middlebury / ETH3D: fx, fy, cx, cy from ``cam0``, the baseline converted from millimetres to
        metres, ``doffs`` as stored. KITTI: from ``P2`` (the left colour camera), the baseline
        (P2[0, 3] − P3[0, 3]) / P2[0, 0] already in metres, doffs 0.

        Raises:
            ConfigError: for another type, or values :class:`Intrinsics` rejects.
        """
        if isinstance(calib, MiddleburyCalib):
            return cls(
                fx=calib.focal,
                fy=float(calib.cam0[1, 1]),
                cx=calib.cx,
                cy=calib.cy,
                baseline=calib.baseline / 1000.0,
                doffs=calib.doffs,
            )
        if isinstance(calib, KittiCalib):
            return cls(fx=calib.focal, fy=float(calib.P2[1, 1]), cx=calib.cx, cy=calib.cy, baseline=calib.baseline)
        raise ConfigError(f"calib: expected a MiddleburyCalib or KittiCalib (read_calib), got {type(calib).__name__}")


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


def camera_normals_from_disparity_normals(normals_d: np.ndarray, disparity: np.ndarray, intr: Intrinsics) -> np.ndarray:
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
    The network's disparity-space normal is n_d = (n1, n2, n3) ∝ (−a, −b, 1), i.e.
    a = −n1/n3, b = −n2/n3; multiplying by n3 > 0 (no division):

        n_cam = normalise(fx·n1, fy·n2, −n3·D − n1·(x − cx) − n2·(y − cy)).

    A fronto-parallel plane (n_d = (0, 0, 1)) gives (0, 0, −1). n_d must be the true-derivative
    normal of this disparity map's resolution (the default ``normalised=True`` ground truth);
    its scale does not matter.

    Args:
        normals_d: (H, W, 3) disparity-space normals (any positive length), n3 > 0.
        disparity: (H, W) disparity, pixels, at the resolution of ``intr``.
        intr: the camera.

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
    nd = _map("normals_d", normals_d, channels=3)
    d = _map("disparity", disparity)
    if nd.shape[:2] != d.shape:
        raise ShapeError(f"normals_d: expected shape {(*d.shape, 3)} to match disparity {d.shape}, got {nd.shape}")
    xs, ys = pixel_grid(*d.shape)
    big_d = d + intr.doffs
    n1, n2, n3 = nd[..., 0], nd[..., 1], nd[..., 2]
    with np.errstate(invalid="ignore", over="ignore"):
        n = np.stack((intr.fx * n1, intr.fy * n2, -n3 * big_d - n1 * (xs - intr.cx) - n2 * (ys - intr.cy)), axis=-1)
        length = np.linalg.norm(n, axis=-1)
        ok = np.isfinite(big_d) & (big_d > 0) & np.isfinite(nd).all(axis=-1) & (n3 > 0)
        ok &= np.isfinite(length) & (length > 0)
    out = np.full(n.shape, np.nan)
    out[ok] = n[ok] / length[ok, None]
    return out
