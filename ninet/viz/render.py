"""The preview picture of a point cloud: a virtual camera, display colours, and two renderers.

:func:`render_image` draws a :class:`~ninet.pointcloud.PointCloud` from the :func:`preview_camera`
(behind and above the left camera, looking along +Z) with Open3D's offscreen renderer, run in a
child process so a driver crash cannot take this one down, or with a NumPy z-buffered splat where
that renderer cannot start; :func:`render_point_cloud` writes the picture as a PNG
(:func:`ninet.viz.save_png`, atomically).

Coordinates: the left camera's frame, X right, Y down, Z forward, metres.
"""

from __future__ import annotations

import logging
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from ninet.errors import ConfigError, NinetError
from ninet.io.files import check_output_file
from ninet.pointcloud import PointCloud
from ninet.viz.images import save_png

logger = logging.getLogger(__name__)

#: preview renderers: ``auto`` tries Open3D's offscreen renderer and falls back to the NumPy splat
RENDERERS = ("auto", "open3d", "splat")
#: file extensions of the preview picture
PREVIEW_EXTENSIONS = (".png",)
#: preview background, RGB uint8
BACKGROUND = (24, 24, 28)
#: seconds the Open3D render child may take before the splat is used instead
RENDER_TIMEOUT_S = 120.0


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) world → camera extrinsic, OpenCV axes (x right, y down, z forward), world Y down."""
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross((0.0, 1.0, 0.0), forward)
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack((right, down, forward))
    extrinsic = np.eye(4)
    extrinsic[:3, :3] = rotation
    extrinsic[:3, 3] = -rotation @ eye
    return extrinsic


def preview_camera(points: np.ndarray, size: tuple[int, int] = (480, 640)) -> tuple[np.ndarray, np.ndarray]:
    """The virtual camera of the preview: behind and above the camera origin, looking along +Z.

    The eye is at (0, −0.15·z̃, −0.3·z̃) (z̃ the median depth; Y is down, so −Y is above) and looks
    at the cloud's median point; the focal length makes 99.5 % of the points fit in the picture.

    Args:
        points: (N, 3) metres, N ≥ 1.
        size: (height, width) of the picture, pixels.

    Returns:
        ``(K, extrinsic)``: (3, 3) intrinsics in pixels and (4, 4) world → camera transform.
    """
    height, width = size
    target = np.median(points, axis=0)
    z = max(float(target[2]), 1e-3)
    eye = np.array([0.0, -0.15 * z, -0.3 * z])
    extrinsic = _look_at(eye, target)
    local = points @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    front = local[local[:, 2] > 1e-6]
    focal = float(max(width, height))
    if len(front):
        u = np.percentile(np.abs(front[:, 0] / front[:, 2]), 99.5)
        v = np.percentile(np.abs(front[:, 1] / front[:, 2]), 99.5)
        candidates = [0.45 * width / u if u > 1e-9 else np.inf, 0.45 * height / v if v > 1e-9 else np.inf]
        if np.isfinite(min(candidates)):
            focal = float(min(candidates))
    intrinsic = np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return intrinsic, extrinsic


def _display_colors(cloud: PointCloud) -> np.ndarray:
    """(N, 3) float RGB in [0, 1]: the cloud's colours, else its normals, else a depth colour map."""
    if cloud.colors is not None:
        return np.clip(cloud.colors, 0.0, 1.0)
    if cloud.normals is not None:
        return np.clip(0.5 - 0.5 * cloud.normals, 0.0, 1.0)  # facing the camera (0, 0, −1) → light blue
    z = cloud.points[:, 2]
    lo, hi = np.percentile(z, [2, 98]) if len(z) else (0.0, 1.0)
    t = np.clip((z - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]
    return lut[np.round((1.0 - t) * 255).astype(np.int64)] / 255.0  # near = red, far = blue


def _point_size(count: int, size: tuple[int, int]) -> int:
    return int(np.clip(math.ceil(math.sqrt(size[0] * size[1] / max(count, 1))), 1, 6))


def _splat(points, colors, intrinsic, extrinsic, size, point_size) -> np.ndarray:
    """Z-buffered square splats of ``point_size`` pixels: (H, W, 3) uint8 RGB."""
    height, width = size
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    local = points @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    front = local[:, 2] > 1e-6
    local, rgb = local[front], (np.clip(colors[front], 0, 1) * 255 + 0.5).astype(np.uint8)
    if not len(local):
        return image
    u = intrinsic[0, 0] * local[:, 0] / local[:, 2] + intrinsic[0, 2]
    v = intrinsic[1, 1] * local[:, 1] / local[:, 2] + intrinsic[1, 2]
    offsets = np.arange(point_size) - (point_size - 1) // 2
    us, vs, zs, ids = [], [], [], []
    base_u, base_v = np.round(u).astype(np.int64), np.round(v).astype(np.int64)
    index = np.arange(len(local))
    for dy in offsets:
        for dx in offsets:
            us.append(base_u + dx)
            vs.append(base_v + dy)
            zs.append(local[:, 2])
            ids.append(index)
    us, vs, zs, ids = (np.concatenate(a) for a in (us, vs, zs, ids))
    inside = (us >= 0) & (us < width) & (vs >= 0) & (vs < height)
    flat, zs, ids = (vs * width + us)[inside], zs[inside], ids[inside]
    order = np.lexsort((zs, flat))  # by pixel, nearest first
    flat, ids = flat[order], ids[order]
    first = np.ones(len(flat), dtype=bool)
    first[1:] = flat[1:] != flat[:-1]
    image.reshape(-1, 3)[flat[first]] = rgb[ids[first]]
    return image


#: the Open3D child: argv = input .npz, output .npy; imports only numpy and open3d
_OPEN3D_CHILD = r"""
import sys
import numpy as np
import open3d as o3d
data = np.load(sys.argv[1], allow_pickle=False)
height, width = (int(v) for v in data["size"])
renderer = o3d.visualization.rendering.OffscreenRenderer(width, height)
try:
    renderer.scene.view.set_post_processing(False)
    # with post-processing off the background is taken as sRGB-encoded and decoded: encode it first
    c = data["background"]
    c = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    renderer.scene.set_background(np.append(c, 1.0))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(data["points"]))
    cloud.colors = o3d.utility.Vector3dVector(data["colors"])
    material = o3d.visualization.rendering.MaterialRecord()
    material.shader = "defaultUnlit"
    material.point_size = float(data["point_size"])
    renderer.scene.add_geometry("cloud", cloud, material)
    renderer.setup_camera(data["intrinsic"], data["extrinsic"], width, height)
    image = np.asarray(renderer.render_to_image())
    np.save(sys.argv[2], np.ascontiguousarray(image[:, :, :3]))
finally:
    renderer.scene.clear_geometry()
    del renderer
"""


def _render_open3d(points, colors, intrinsic, extrinsic, size, point_size) -> np.ndarray:
    """Open3D's offscreen (EGL/Vulkan) renderer, in a child process so a driver crash cannot take this one down."""
    with tempfile.TemporaryDirectory(prefix="ninet-render-") as folder:
        request, result = Path(folder, "in.npz"), Path(folder, "out.npy")
        np.savez(
            request,
            points=points.astype(np.float64),
            colors=colors.astype(np.float64),
            intrinsic=intrinsic,
            extrinsic=extrinsic,
            size=np.array(size),
            point_size=np.array(point_size),
            background=np.array(BACKGROUND, dtype=np.float64) / 255.0,
        )
        try:
            child = subprocess.run(
                [sys.executable, "-c", _OPEN3D_CHILD, str(request), str(result)],
                capture_output=True,
                text=True,
                timeout=RENDER_TIMEOUT_S,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired) as error:
            raise NinetError(f"Open3D offscreen renderer did not run: {error}") from error
        if child.returncode != 0 or not result.exists():
            lines = [line for line in (child.stderr or "").splitlines() if line.strip()]
            reason = lines[-1] if lines else f"exit code {child.returncode}"
            raise NinetError(f"Open3D offscreen renderer failed: {reason}")
        image = np.load(result, allow_pickle=False)
    if image.shape != (*size, 3) or image.dtype != np.uint8:
        raise NinetError(f"Open3D offscreen renderer returned {image.dtype} {image.shape}, expected uint8 {(*size, 3)}")
    return image


def render_image(
    cloud: PointCloud, size: tuple[int, int] = (480, 640), renderer: str = "auto"
) -> tuple[np.ndarray, str]:
    """Draw ``cloud`` from the :func:`preview_camera`.

    Points are coloured by the cloud's colours, else by their normals, else by depth (turbo, near
    red) on a dark grey background (:data:`BACKGROUND`).

    Args:
        cloud: the point cloud (an empty one gives the plain background).
        size: (height, width) of the picture, pixels.
        renderer: ``"open3d"`` (Open3D ``OffscreenRenderer``, EGL/Vulkan, in a child process),
            ``"splat"`` (NumPy z-buffered square splats) or ``"auto"``: Open3D, and the splat
            where the offscreen renderer cannot start (logged as a warning).

    Returns:
        ``(rgb, used)``: (H, W, 3) uint8 RGB and the renderer used, ``"open3d"`` or ``"splat"``.

    Raises:
        ConfigError: an unknown renderer or a bad size.
        NinetError: ``renderer="open3d"`` and the offscreen renderer failed.
    """
    if renderer not in RENDERERS:
        raise ConfigError(f"unknown renderer '{renderer}'; known renderers: {', '.join(RENDERERS)}")
    height, width = (int(v) for v in size)
    if height < 8 or width < 8:
        raise ConfigError(f"render size must be at least 8×8 pixels, got {width}×{height} (W×H)")
    size = (height, width)
    if len(cloud) == 0:
        image = np.empty((height, width, 3), dtype=np.uint8)
        image[:] = BACKGROUND
        return image, "splat"
    intrinsic, extrinsic = preview_camera(cloud.points, size)
    colors = _display_colors(cloud)
    point_size = _point_size(len(cloud), size)
    if renderer in ("auto", "open3d"):
        try:
            return _render_open3d(cloud.points, colors, intrinsic, extrinsic, size, point_size), "open3d"
        except NinetError as error:
            if renderer == "open3d":
                raise
            logger.warning("%s; drawing the preview with the NumPy splat renderer instead", error)
    return _splat(cloud.points, colors, intrinsic, extrinsic, size, point_size), "splat"


def check_preview_path(path: str | os.PathLike) -> Path:
    """``Path(path)`` if :func:`render_point_cloud` can write it (:func:`ninet.io.files.check_output_file`:
    a ``.png`` name, not a folder, in a folder that exists or can be created, writable).

    Raises:
        DataError: one line starting with the path, naming the problem.
    """
    return check_output_file(path, PREVIEW_EXTENSIONS, "preview")


def render_point_cloud(
    cloud: PointCloud, path: str | os.PathLike, size: tuple[int, int] = (480, 640), renderer: str = "auto"
) -> Path:
    """Write a preview PNG of ``cloud`` (:func:`render_image`); logs which renderer drew it.

    Returns:
        ``path``.

    Raises:
        DataError: ``path`` is not a ``.png`` or cannot be written (checked before drawing,
            :func:`check_preview_path`); and as :func:`render_image`.
    """
    path = check_preview_path(path)
    rgb, used = render_image(cloud, size, renderer)
    logger.info("rendered %d points to %s with the %s renderer", len(cloud), path, used)
    return save_png(path, rgb)
