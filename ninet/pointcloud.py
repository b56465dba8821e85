"""Coloured point clouds with normals from a disparity map: build, filter, write (PLY/PCD).

:func:`build_point_cloud` back-projects a left-view disparity map through :class:`~ninet.geometry.Intrinsics`
and filters it; :func:`write_point_cloud` writes it with Open3D, atomically; :func:`summary` gives the
numbers a person checks first. The preview picture is :mod:`ninet.viz.render`.

Coordinates: the left camera's frame, X right, Y down, Z forward, metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ninet.errors import ConfigError, DataError
from ninet.geometry import (
    Intrinsics,
    camera_normals_from_disparity_normals,
    depth_from_disparity,
    points_from_depth,
)
from ninet.io.files import atomic_write, check_output_file

#: point-cloud file extensions :func:`write_point_cloud` accepts
CLOUD_EXTENSIONS = (".ply", ".pcd")


@dataclass
class PointCloud:
    """A point cloud in the left camera's frame.

    Attributes:
        points: (N, 3) float64 (X, Y, Z), metres; all finite, Z > 0.
        colors: (N, 3) float64 RGB in [0, 1], or None.
        normals: (N, 3) float64 unit normals facing the camera (n·P ≤ 0), or None.
        pixels: (N, 2) int64 (x, y) pixel each point came from.
        removed: points dropped by each filter, in the order applied: ``invalid`` (non-finite or
            ≤ min_disparity disparity, no finite depth, a non-finite network normal), ``max_depth``,
            ``confidence``, ``edges``, ``outliers``.
    """

    points: np.ndarray
    colors: np.ndarray | None
    normals: np.ndarray | None
    pixels: np.ndarray
    removed: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)


def _name(sources: Mapping[str, str] | None, key: str) -> str:
    return str((sources or {}).get(key, key))


def _size(shape) -> str:
    """``"W×H"`` (the image convention) of an (H, W, …) shape."""
    return f"{shape[1]}×{shape[0]}"


def _real(array, label: str, name: str, shapes: str) -> np.ndarray:
    array = np.asarray(array)
    if array.dtype.kind not in "biuf":
        raise DataError(f"{name}: expected real numbers for the {label}, got dtype {array.dtype}")
    if array.ndim not in (2, 3) or 0 in array.shape:
        raise DataError(f"{name}: expected a {shapes} {label}, got shape {array.shape}")
    return array


def _check_same_size(array: np.ndarray, label: str, name: str, disparity_shape, disparity_name: str) -> None:
    if array.shape[:2] != tuple(disparity_shape):
        what = f"the {label} {name}" if name != label else f"the {label}"
        raise DataError(
            f"{disparity_name}: {_size(disparity_shape)} but {what} is {_size(array.shape)} (they must be the same size)"
        )


def _colors(image, shape, sources) -> np.ndarray:
    name = _name(sources, "image")
    image = _real(image, "image", name, "(H, W, 3) or (H, W)")
    _check_same_size(image, "image", name, shape, _name(sources, "disparity"))
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.shape[2] == 4:
        image = image[:, :, :3]
    if image.shape[2] != 3:
        raise DataError(f"{name}: expected an RGB image (H, W, 3), got shape {image.shape}")
    if image.dtype == np.uint8:
        return image.astype(np.float64) / 255.0
    if image.dtype == np.uint16:
        return image.astype(np.float64) / 65535.0
    rgb = image.astype(np.float64)
    if image.dtype.kind in "iu" or np.nanmax(rgb, initial=0.0) > 1.0:
        return np.clip(rgb / 255.0, 0.0, 1.0)  # 0 … 255 integers stored as another type
    return np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)


def _check_principal_point(intr: Intrinsics, shape, calib_name: str, disparity_name: str) -> None:
    """DataError unless (cx, cy) lies on the image, x in [−0.5, W − 0.5] and y in [−0.5, H − 0.5]
    (pixel centres at integers, as :mod:`ninet.geometry` has it)."""
    height, width = shape
    if not (-0.5 <= intr.cx <= width - 0.5 and -0.5 <= intr.cy <= height - 0.5):
        raise DataError(
            f"{calib_name}: principal point ({intr.cx:g}, {intr.cy:g}) px lies outside the {width}×{height} (W×H) "
            f"disparity {disparity_name}: is this the calibration of these images, at this resolution?"
        )


def _edge_mask(depth: np.ndarray, valid: np.ndarray, threshold: float) -> np.ndarray:
    """True at valid pixels that lie behind a valid 4-neighbour q by more than ``threshold``·Z_q."""
    z = np.where(valid, depth, np.nan)
    behind = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            a = z.take(range(z.shape[axis] - 1), axis=axis)
            b = z.take(range(1, z.shape[axis]), axis=axis)
            a_behind = a - b > threshold * b  # NaN compares False: invalid neighbours never count
            b_behind = b - a > threshold * a
            index = [slice(None), slice(None)]
            index[axis] = slice(0, -1)
            behind[tuple(index)] |= a_behind
            index[axis] = slice(1, None)
            behind[tuple(index)] |= b_behind
    return behind & valid


def _o3d_cloud(points: np.ndarray):
    import open3d as o3d

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))


def build_point_cloud(
    disparity: np.ndarray,
    intr: Intrinsics,
    image: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    confidence: np.ndarray | None = None,
    min_disparity: float = 0.5,
    max_depth: float | None = None,
    min_confidence: float | None = None,
    edge_filter: bool = True,
    outliers: bool = True,
    *,
    edge_threshold: float = 0.05,
    outlier_neighbors: int = 20,
    outlier_std: float = 2.0,
    normal_neighbors: int = 30,
    estimate_normals: bool = True,
    normal_gain: float = 1.0,
    sources: Mapping[str, str] | None = None,
) -> PointCloud:
    """Back-project a disparity map into a filtered point cloud.

    Filters, in order (the counts land in :attr:`PointCloud.removed`):

    1. ``invalid``: disparity not finite or ≤ ``min_disparity`` (NaN and negative values are
       filtered, not an error), no finite depth, or a non-finite network normal;
    2. ``max_depth``: depth > ``max_depth`` metres;
    3. ``confidence``: confidence < ``min_confidence`` (or not finite);
    4. ``edges`` (``edge_filter``): flying pixels at depth discontinuities: a pixel is dropped when
       it lies behind a 4-neighbour q that passed filters 1–3 by more than ``edge_threshold`` of q's depth,
       Z − Z_q > edge_threshold · Z_q (equivalently a relative disparity jump). Only the far side
       of a jump goes, so foreground silhouettes and thin objects stay;
    5. ``outliers``: Open3D ``remove_statistical_outlier`` (``outlier_neighbors`` neighbours, mean
       distance above ``outlier_std`` standard deviations); skipped below ``outlier_neighbors`` + 1 points.

    Normals: the network's disparity-space ``normals`` converted by
    :func:`~ninet.geometry.camera_normals_from_disparity_normals` when given; else (``estimate_normals``)
    Open3D ``estimate_normals`` over ``normal_neighbors`` nearest neighbours, oriented towards the
    camera at the origin.

    Args:
        disparity: (H, W) left-view disparity, pixels, at the resolution of ``intr``.
        intr: the camera; baseline in metres; its ``size``, when known, must be the disparity's, and its
            principal point must lie on the image.
        image: (H, W, 3) RGB (uint8, uint16 or float in [0, 1]) or (H, W) grey; the colours.
        normals: (H, W, 3) disparity-space normals (§5), z > 0, of kernel gain ``normal_gain``.
        confidence: (H, W) per-pixel confidence (higher is better).
        min_disparity: pixels; keep d > min_disparity (≥ 0).
        max_depth: metres, or None for no limit.
        min_confidence: keep confidence ≥ this; needs ``confidence``.
        edge_filter, outliers: switch filters 4 and 5.
        edge_threshold: relative depth jump of filter 4 (≥ 0).
        outlier_neighbors, outlier_std: parameters of filter 5.
        normal_neighbors: KNN of Open3D's normal estimation.
        estimate_normals: estimate normals when ``normals`` is None (False: ``normals`` stays None).
        normal_gain: the kernel gain of ``normals`` (:func:`~ninet.geometry.rescale_normals`): 1 for a
            :class:`~ninet.io.prediction.Prediction`'s, ``NINetConfig.normal_gain`` for a network's raw ones.
        sources: file names for the messages, by argument name: ``{"disparity": "disp.npy",
            "image": "left.png", "normals": …, "confidence": …, "calib": "calib.txt"}``.

    Returns:
        The :class:`PointCloud`; empty (0 points) when every pixel is filtered out.

    Raises:
        DataError: an array that is not real-valued, a wrong shape or a size that differs from the
            disparity's, naming the files (``"disp.npy: 960×540 but the image left.png is 1242×375"``,
            sizes W×H), a disparity of another size than ``intr.size``, or a principal point off the image.
        ConfigError: ``min_confidence`` without ``confidence``, or a negative/non-finite threshold.
    """
    disparity_name = _name(sources, "disparity")
    d = _real(disparity, "disparity", disparity_name, "(H, W)")
    if d.ndim != 2:
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[:, :, 0]
        else:
            raise DataError(f"{disparity_name}: expected a (H, W) disparity map, got shape {d.shape}")
    d = d.astype(np.float64)
    shape = d.shape
    if intr.size is not None and shape != intr.size:
        raise DataError(
            f"{disparity_name}: {_size(shape)} but {_name(sources, 'calib')} is for {_size(intr.size)} images (W×H)"
        )
    _check_principal_point(intr, shape, _name(sources, "calib"), disparity_name)
    for label, value in (("min_disparity", min_disparity), ("edge_threshold", edge_threshold)):
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"{label} must be a finite number ≥ 0, got {value}")
    if max_depth is not None and not (max_depth > 0):
        raise ConfigError(f"max_depth must be > 0 metres, got {max_depth}")
    if min_confidence is not None and confidence is None:
        raise ConfigError("min_confidence needs a confidence map")

    colors = _colors(image, shape, sources) if image is not None else None
    camera_normals = None
    if normals is not None:
        name = _name(sources, "normals")
        nd = _real(normals, "normals", name, "(H, W, 3)")
        _check_same_size(nd, "normals", name, shape, disparity_name)
        if nd.ndim != 3 or nd.shape[2] != 3:
            raise DataError(f"{name}: expected (H, W, 3) normals, got shape {nd.shape}")
        camera_normals = camera_normals_from_disparity_normals(nd, d, intr, normal_gain)
    conf = None
    if confidence is not None:
        name = _name(sources, "confidence")
        conf = _real(confidence, "confidence", name, "(H, W)")
        _check_same_size(conf, "confidence", name, shape, disparity_name)
        if conf.ndim == 3 and conf.shape[2] == 1:
            conf = conf[:, :, 0]
        if conf.ndim != 2:
            raise DataError(f"{name}: expected a (H, W) confidence map, got shape {conf.shape}")

    removed: dict[str, int] = {}
    depth = depth_from_disparity(d, intr)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > min_disparity) & np.isfinite(depth) & (depth > 0)
    if camera_normals is not None:
        valid &= np.isfinite(camera_normals).all(axis=-1)
    removed["invalid"] = int(valid.size - valid.sum())

    def drop(label: str, bad: np.ndarray) -> None:
        nonlocal valid
        bad = bad & valid
        removed[label] = int(bad.sum())
        valid = valid & ~bad

    if max_depth is not None:
        with np.errstate(invalid="ignore"):
            drop("max_depth", depth > max_depth)
    if conf is not None and min_confidence is not None:
        with np.errstate(invalid="ignore"):
            drop("confidence", ~(np.isfinite(conf) & (conf >= min_confidence)))
    if edge_filter:
        drop("edges", _edge_mask(depth, valid, edge_threshold))

    ys, xs = np.nonzero(valid)
    points = points_from_depth(depth, intr)[ys, xs]
    pixels = np.stack((xs, ys), axis=1).astype(np.int64)
    cloud_colors = colors[ys, xs] if colors is not None else None
    cloud_normals = camera_normals[ys, xs] if camera_normals is not None else None

    removed["outliers"] = 0
    if outliers and len(points) > outlier_neighbors:
        _, kept = _o3d_cloud(points).remove_statistical_outlier(nb_neighbors=outlier_neighbors, std_ratio=outlier_std)
        kept = np.asarray(kept, dtype=np.int64)
        removed["outliers"] = len(points) - len(kept)
        points, pixels = points[kept], pixels[kept]
        cloud_colors = cloud_colors[kept] if cloud_colors is not None else None
        cloud_normals = cloud_normals[kept] if cloud_normals is not None else None

    if cloud_normals is None and estimate_normals and len(points) >= 3:
        import open3d as o3d

        pcd = _o3d_cloud(points)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=normal_neighbors))
        pcd.orient_normals_towards_camera_location(np.zeros(3))
        cloud_normals = np.asarray(pcd.normals, dtype=np.float64).copy()
        cloud_normals[~np.isfinite(cloud_normals).all(axis=1)] = (0.0, 0.0, -1.0)
    return PointCloud(
        points=points.astype(np.float64),
        colors=None if cloud_colors is None else cloud_colors.astype(np.float64),
        normals=cloud_normals,
        pixels=pixels,
        removed=removed,
    )


def _to_o3d(cloud: PointCloud):
    import open3d as o3d

    pcd = _o3d_cloud(cloud.points)
    if cloud.colors is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.ascontiguousarray(cloud.colors, dtype=np.float64))
    if cloud.normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(cloud.normals, dtype=np.float64))
    return pcd


def check_cloud_path(path: str | os.PathLike) -> Path:
    """``Path(path)`` if :func:`write_point_cloud` can write it (:func:`ninet.io.files.check_output_file`:
    a ``.ply`` or ``.pcd`` name, not a folder, in a folder that exists or can be created, writable).

    Raises:
        DataError: one line starting with the path, naming the problem.
    """
    return check_output_file(path, CLOUD_EXTENSIONS, "point-cloud")


def write_point_cloud(path: str | os.PathLike, cloud: PointCloud) -> Path:
    """Write ``cloud`` with Open3D (binary ``.ply`` or ``.pcd``, chosen by extension), atomically.

    The file is written to a temporary name in the same folder (same extension) and moved over
    ``path`` only once complete, so an existing file is never left half-written.

    Returns:
        ``path``.

    Raises:
        DataError: another extension (lists the supported ones), an empty cloud, or a file that
        cannot be written.
    """
    import open3d as o3d

    path = check_cloud_path(path)
    if len(cloud) == 0:
        raise DataError(f"{path}: the point cloud is empty (every pixel was filtered out); nothing written")

    def write(temporary: Path) -> None:
        try:
            ok = o3d.io.write_point_cloud(str(temporary), _to_o3d(cloud), write_ascii=False)
        except Exception as error:  # Open3D raises RuntimeError for some I/O failures
            raise DataError(f"{path}: cannot write the point cloud: {error}") from error
        if not ok:
            raise DataError(f"{path}: Open3D could not write the point cloud")

    return atomic_write(path, write, suffix=path.suffix)  # Open3D picks the format by the extension


def summary(cloud: PointCloud) -> dict:
    """``{"points", "depth_min", "depth_median", "depth_max" (metres, None when empty), "has_colors", "has_normals"}``."""
    z = cloud.points[:, 2] if len(cloud) else None
    return {
        "points": len(cloud),
        "depth_min": float(z.min()) if z is not None else None,
        "depth_median": float(np.median(z)) if z is not None else None,
        "depth_max": float(z.max()) if z is not None else None,
        "has_colors": cloud.colors is not None,
        "has_normals": cloud.normals is not None,
    }
