"""The one-command demo: a synthetic pair with exact ground truth → disparity, normals, point cloud, preview.

The pair is rendered on the spot (procedural textures only, no third-party images), so the demo needs
no download and can report its own error against exact ground truth.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

#: the first seed from 2026 on whose left view is at most DEMO_MAX_LOW_TEXTURE low texture (seed 2026
#: was 94 %: a pair no matcher can solve, SGBM included); a criterion on the image, not on any score
DEMO_SEED = 2027
DEMO_SIZE = (320, 640)
#: bound on the share of low-texture pixels (:func:`ninet.eval.breakdown.low_texture`) of the demo's
#: left view; the median Middlebury 2005/2006 view is 34 %
DEMO_MAX_LOW_TEXTURE = 0.4
#: the demo's virtual camera: focal length (px) and baseline (m)
DEMO_FOCAL, DEMO_BASELINE = 512.0, 0.2


def demo_scene(seed: int = DEMO_SEED) -> dict[str, np.ndarray]:
    """The demo's synthetic scene (:func:`ninet.data.synth.scene.render_scene` at :data:`DEMO_SIZE`):
    ``left``, ``right`` (H, W, 3) uint8 and ``disparity`` (H, W) px, exact."""
    from ninet.data.synth.scene import SynthConfig, render_scene

    return render_scene(seed, SynthConfig.for_size(*DEMO_SIZE))


def run_demo(out: str | Path = "demo", checkpoint: str | Path | None = None, device: str = "auto",
             precision: str = "auto") -> dict[str, Any]:  # fmt: skip
    """Render the demo pair, infer, build and render the point cloud; returns paths, metrics and timings.

    Raises:
        ConfigError, CheckpointError, DataError: bad options, checkpoint or output folder, before
            anything is written.
    """
    from ninet import io, viz
    from ninet.geometry import Intrinsics
    from ninet.eval import summarize
    from ninet.io.prediction import write_prediction
    from ninet.predict import open_predictor
    from ninet.pointcloud import build_point_cloud, summary, write_point_cloud
    from ninet.viz.render import render_point_cloud

    from ninet.predict.batch import check_output_folder

    out = Path(out)
    timings: dict[str, float] = {}
    check_output_folder(out)  # the options and the folder first: nothing is written before they pass
    start = time.perf_counter()
    predictor = open_predictor("network", checkpoint, device=device, precision=precision)
    timings["load_model_s"] = time.perf_counter() - start

    start = time.perf_counter()
    scene = demo_scene()
    paths = {"left.png": io.write_image(out / "left.png", scene["left"]), "right.png": io.write_image(out / "right.png", scene["right"])}
    timings["render_pair_s"] = time.perf_counter() - start
    prediction = predictor.predict(scene["left"], scene["right"])
    timings["network_s"] = prediction.seconds
    paths.update(write_prediction(out, prediction, pictures=viz.prediction_pictures(prediction)))

    import torch

    metrics = summarize(torch.from_numpy(prediction.disparity)[None, None], torch.from_numpy(scene["disparity"])[None, None],
                        torch.ones(1, 1, *DEMO_SIZE, dtype=torch.bool))  # fmt: skip
    error = np.abs(prediction.disparity - scene["disparity"])
    # prediction and ground truth on the ground truth's range (viz.disparity_range), each with its colour bar
    panel = viz.prediction_panel(scene["left"], prediction.disparity, normals=prediction.normals, error=error,
                                 ground_truth=scene["disparity"])  # fmt: skip
    paths["panel.png"] = viz.save_png(out / "panel.png", panel)

    start = time.perf_counter()
    h, w = DEMO_SIZE
    intrinsics = Intrinsics.from_values(DEMO_FOCAL, DEMO_FOCAL, w / 2, h / 2, DEMO_BASELINE)
    cloud = build_point_cloud(prediction.disparity, intrinsics, image=scene["left"], normals=prediction.normals,
                              confidence=prediction.confidence)  # fmt: skip
    paths["cloud.ply"] = write_point_cloud(out / "cloud.ply", cloud)
    paths["preview.png"] = render_point_cloud(cloud, out / "preview.png")
    timings["point_cloud_s"] = time.perf_counter() - start
    return {"paths": {k: str(v) for k, v in paths.items()}, "metrics": metrics, "cloud": summary(cloud), "timings": timings,
            "model": predictor.source, "device": str(predictor.device), "precision": predictor.precision}  # fmt: skip
