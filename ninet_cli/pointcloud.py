"""``ninet pointcloud --pred OUT | --disp D --calib C``: a coloured point cloud with normals (PLY/PCD), a preview."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ninet.errors import DataError
from ninet_cli._util import console


def pointcloud_command(
    disp: Annotated[
        Path | None, typer.Option("--disp", help="Left-view disparity, pixels: .npy, .pfm (or KITTI .png).")
    ] = None,
    pred: Annotated[
        Path | None,
        typer.Option("--pred", help="A `ninet infer` output folder: disparity, normals, confidence (not with --disp)."),
    ] = None,
    calib: Annotated[
        Path | None,
        typer.Option(
            "--calib", help="Calibration: KITTI (P2/P3) or Middlebury / ETH3D calib.txt (not with --fx … --doffs)."
        ),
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

    The disparity (and normals, confidence) come from --pred OUT (what `ninet infer -o OUT` wrote) or from
    --disp (--normals, --confidence). NaN, negative and tiny disparities are filtered, not fatal; the output
    is written atomically, after every check (both output paths are checked before anything is read).
    """
    # the library (NumPy, OpenCV, Open3D) loads here, not when `ninet --help` imports this module
    from ninet.geometry import resolve_intrinsics
    from ninet.io.calib import read_intrinsics
    from ninet.io.disparity import read_disparity
    from ninet.io.image import read_image
    from ninet.io.prediction import read_confidence, read_normals, read_prediction
    from ninet.pointcloud import build_point_cloud, check_cloud_path, summary, write_point_cloud
    from ninet.viz import save_png
    from ninet.viz.render import RENDERERS, check_preview_path, render_image

    output = check_cloud_path(output)
    if render is not None:
        render = check_preview_path(render)
    if renderer not in RENDERERS:
        raise DataError(f"--renderer must be one of {', '.join(RENDERERS)}, not '{renderer}'")
    if pred is not None and (disp, normals, confidence) != (None, None, None):
        raise DataError("give either --pred (a `ninet infer` folder) or --disp/--normals/--confidence, not both")
    if pred is None and disp is None:
        raise DataError("no disparity: give --disp (a disparity file) or --pred (a `ninet infer` output folder)")

    camera = read_intrinsics(calib) if calib is not None else None
    intr = resolve_intrinsics(camera, fx, fy, cx, cy, baseline, doffs, calib_name=str(calib))
    if pred is not None:
        prediction = read_prediction(pred)
        disparity, nd, conf = prediction.disparity, prediction.normals, prediction.confidence
        files = {"disparity": pred / "disp.npy", "normals": pred / "normals.npy", "confidence": pred / "confidence.npy"}
    else:
        disparity, _ = read_disparity(disp)
        nd = read_normals(normals) if normals is not None else None
        conf = read_confidence(confidence) if confidence is not None else None
        files = {"disparity": disp, "normals": normals, "confidence": confidence}
    if min_confidence is not None and conf is None:
        raise DataError("--min-confidence needs --confidence (or confidence.npy in the --pred folder)")
    rgb = read_image(image) if image is not None else None
    sources = {key: str(path) for key, path in {**files, "image": image}.items()}
    sources["calib"] = str(calib) if calib is not None else "--cx/--cy"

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
        raise DataError(f"{files['disparity']}: no points left after filtering ({removed}); nothing written")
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
