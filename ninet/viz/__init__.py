"""Pictures people look at: colour maps with scale bars, labelled panels, curves, point-cloud previews.

>>> from ninet import viz
>>> viz.colorize_disparity(disparity)           # (H, W) px → (H + bar, W, 3) uint8 RGB
>>> viz.save_png("out/disp.png", image)

``images`` holds the colour maps and panels, ``plot`` the line plots, ``render`` the offscreen
point-cloud renderer (imported on its own: it may load Open3D).
"""

from ninet.viz.images import (
    KITTI_ERROR_COLORS,
    KITTI_ERROR_THRESHOLDS,
    NORMAL_DISPLAY_GAIN,
    colorize_confidence,
    colorize_disparity,
    colorize_error,
    colorize_normals,
    label,
    prediction_panel,
    prediction_pictures,
    save_png,
    scale_bar_height,
    tile,
)
from ninet.viz.plot import PALETTE, plot_curves

__all__ = [
    "KITTI_ERROR_COLORS", "KITTI_ERROR_THRESHOLDS", "NORMAL_DISPLAY_GAIN", "PALETTE", "colorize_confidence", "colorize_disparity",
    "colorize_error", "colorize_normals", "label", "plot_curves", "prediction_panel", "prediction_pictures", "save_png",
    "scale_bar_height", "tile",
]
