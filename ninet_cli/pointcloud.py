"""``ninet pointcloud --disp D --calib C``: a coloured point cloud with normals (PLY/PCD) and a preview PNG."""

from __future__ import annotations

import io
from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ninet.errors import ConfigError, DataError
from ninet.geometry import Intrinsics
from ninet.io._files import describe_start, read_bytes
from ninet.io.calib import MiddleburyCalib, read_calib
from ninet.io.disparity import read_disparity
from ninet.io.image import read_image
from ninet.io.pfm import read_pfm
from ninet.pointcloud import build_point_cloud, check_cloud_path, summary, write_point_cloud
from ninet.render import RENDERERS, render_image
from ninet.viz import save_png
from ninet_cli._util import console


def read_array(path: Path, what: str, channels: int | None) -> np.ndarray:
    """A float (H, W) (``channels`` None) or (H, W, channels) map from ``.npy`` or ``.pfm``; DataError naming the file."""
    suffix = path.suffix.lower()
    if suffix == ".pfm":
        array = read_pfm(path)
    elif suffix == ".npy":
        path, data = read_bytes(path, f".npy {what}")
        try:
            array = np.load(io.BytesIO(data), allow_pickle=False)
        except Exception as error:  # noqa: BLE001 - ValueError (pickled / truncated), OSError, EOFError, …
            if not data.startswith(b"\x93NUMPY"):
                raise DataError(f"{path}: not a NumPy .npy file: {describe_start(data)}") from None
            raise DataError(f"{path}: cannot load the .npy array: {error}") from None
    else:
        raise DataError(f"{path}: unsupported {what} file extension {path.suffix or '(none)'!r}; supported: .npy, .pfm")
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "biuf":
        raise DataError(f"{path}: expected a real-valued {what} array, got dtype {getattr(array, 'dtype', '?')}")
    if channels is None and array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    expected = "(H, W)" if channels is None else f"(H, W, {channels})"
    if array.ndim != (2 if channels is None else 3) or (channels is not None and array.shape[2] != channels):
        raise DataError(f"{path}: expected a {expected} {what} array, got shape {array.shape}")
    return array


def resolve_intrinsics(
    calib: Path | None,
    fx: float | None = None,
    fy: float | None = None,
    cx: float | None = None,
    cy: float | None = None,
    baseline: float | None = None,
    doffs: float | None = None,
) -> tuple[Intrinsics, tuple[int, int] | None]:
    """Intrinsics from ``--calib`` (explicit values override its fields) or from --fx --cx --cy --baseline.

    Returns:
        ``(intrinsics, (height, width) the calibration is for, or None)``.

    Raises:
        DataError: the calibration reader's error, values it rejects, or neither --calib nor the
        explicit values.
    """
    explicit = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "baseline": baseline, "doffs": doffs}
    size = None
    if calib is not None:
        parsed = read_calib(calib)
        try:
            values = asdict(Intrinsics.from_calib(parsed))
        except ConfigError as error:
            raise DataError(f"{calib}: {error}") from None
        if isinstance(parsed, MiddleburyCalib):
            size = (parsed.height, parsed.width)
        values.update({key: value for key, value in explicit.items() if value is not None})
    else:
        missing = [f"--{key}" for key in ("fx", "cx", "cy", "baseline") if explicit[key] is None]
        if missing:
            raise DataError(
                f"no camera: give --calib (KITTI / Middlebury / ETH3D calibration file) or all of "
                f"--fx --cx --cy --baseline (missing {' '.join(missing)})"
            )
        values = {key: value for key, value in explicit.items() if value is not None}
        values.setdefault("fy", fx)
    try:
        return Intrinsics(**values), size
    except ConfigError as error:
        raise DataError(f"{calib or 'intrinsics'}: {error}") from None


def pointcloud_command(
    disp: Annotated[Path, typer.Option("--disp", help="Left-view disparity, pixels: .npy, .pfm (or KITTI .png).")],
    calib: Annotated[
        Path | None, typer.Option("--calib", help="Calibration: KITTI (P2/P3) or Middlebury / ETH3D calib.txt.")
    ] = None,
    output: Annotated[Path, typer.Option("-o", "--out", help="Point cloud to write: .ply or .pcd.")] = Path(
        "cloud.ply"
    ),
    image: Annotated[Path | None, typer.Option("--image", help="Left image, for the colours.")] = None,
    normals: Annotated[
        Path | None, typer.Option("--normals", help="Disparity-space normals H×W×3 (.npy or .pfm), e.g. NINet's.")
    ] = None,
    confidence: Annotated[Path | None, typer.Option("--confidence", help="Confidence H×W (.npy or .pfm).")] = None,
    fx: Annotated[float | None, typer.Option("--fx", help="Focal length x, pixels (instead of --calib).")] = None,
    fy: Annotated[float | None, typer.Option("--fy", help="Focal length y, pixels (default: --fx).")] = None,
    cx: Annotated[float | None, typer.Option("--cx", help="Principal point x, pixels.")] = None,
    cy: Annotated[float | None, typer.Option("--cy", help="Principal point y, pixels.")] = None,
    baseline: Annotated[float | None, typer.Option("--baseline", help="Baseline, metres.")] = None,
    doffs: Annotated[
        float | None, typer.Option("--doffs", help="Principal-point x offset cx_right − cx_left, pixels (default 0).")
    ] = None,
    min_disparity: Annotated[float, typer.Option("--min-disparity", help="Drop disparities ≤ this, pixels.")] = 0.5,
    max_depth: Annotated[
        float | None, typer.Option("--max-depth", help="Drop points farther than this, metres.")
    ] = None,
    min_confidence: Annotated[
        float | None, typer.Option("--min-confidence", help="Drop pixels with confidence below this.")
    ] = None,
    no_edge_filter: Annotated[
        bool, typer.Option("--no-edge-filter", help="Keep flying pixels at depth discontinuities.")
    ] = False,
    no_outliers: Annotated[
        bool, typer.Option("--no-outliers", help="Skip Open3D's statistical outlier removal.")
    ] = False,
    render: Annotated[Path | None, typer.Option("--render", help="Also write a preview picture (.png).")] = None,
    renderer: Annotated[
        str, typer.Option("--renderer", help="Preview renderer: auto (Open3D offscreen, else splat), open3d, splat.")
    ] = "auto",
) -> None:
    """Back-project a disparity map into a point cloud (metres, left camera frame) with colours and normals.

    NaN, negative and tiny disparities are filtered, not fatal; the output is written atomically, after every check.
    """
    output = check_cloud_path(output)
    if render is not None and render.suffix.lower() != ".png":
        raise DataError(f"{render}: the preview must be a .png file")
    if renderer not in RENDERERS:
        raise DataError(f"--renderer must be one of {', '.join(RENDERERS)}, not '{renderer}'")
    if min_confidence is not None and confidence is None:
        raise DataError("--min-confidence needs --confidence")

    intr, calib_size = resolve_intrinsics(calib, fx, fy, cx, cy, baseline, doffs)
    disparity, _ = read_disparity(disp)
    if calib_size is not None and disparity.shape != calib_size:
        raise DataError(
            f"{disp}: {disparity.shape[0]}×{disparity.shape[1]} but {calib} is for "
            f"{calib_size[0]}×{calib_size[1]} images (height×width)"
        )
    rgb = read_image(image) if image is not None else None
    nd = read_array(normals, "normals", 3) if normals is not None else None
    conf = read_array(confidence, "confidence", None) if confidence is not None else None
    sources = {"disparity": str(disp), "image": str(image), "normals": str(normals), "confidence": str(confidence)}

    cloud = build_point_cloud(
        disparity,
        intr,
        image=rgb,
        normals=nd,
        confidence=conf,
        min_disparity=min_disparity,
        max_depth=max_depth,
        min_confidence=min_confidence,
        edge_filter=not no_edge_filter,
        outliers=not no_outliers,
        sources=sources,
    )
    if len(cloud) == 0:
        removed = ", ".join(f"{count} {label}" for label, count in cloud.removed.items() if count)
        raise DataError(f"{disp}: no points left after filtering ({removed}); nothing written")
    preview = render_image(cloud, renderer=renderer) if render is not None else None

    write_point_cloud(output, cloud)
    info = summary(cloud)
    removed = ", ".join(f"{label} {count:,}" for label, count in cloud.removed.items() if count) or "none"
    console.print(
        f"wrote {info['points']:,} points to {output} "
        f"(depth {info['depth_min']:.3f}–{info['depth_max']:.3f} m, median {info['depth_median']:.3f} m; "
        f"colours {'yes' if info['has_colors'] else 'no'}, normals {'network' if nd is not None else 'estimated'}; "
        f"removed: {removed})",
        highlight=False,
    )
    if preview is not None:
        save_png(render, preview[0])
        console.print(f"preview {render} ({'Open3D offscreen' if preview[1] == 'open3d' else 'NumPy splat'} renderer)")
