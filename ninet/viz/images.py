"""The pictures people look at: coloured disparity, normals, error and confidence maps, mosaics, charts.

Every function returns an RGB uint8 NumPy array of shape (H, W, 3) (drawn with NumPy + OpenCV, no
matplotlib); :func:`save_png` writes one. Inputs are NumPy arrays (CPU torch tensors are accepted
and converted); non-finite values count as invalid, and invalid pixels are exactly black.

Example:
    >>> import numpy as np
    >>> d = np.tile(np.linspace(0, 64, 320, dtype=np.float32), (120, 1))
    >>> colorize_disparity(d, max_disp=64).shape[:2] == (120 + scale_bar_height(320), 320)
    True
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ninet.config import NORMAL_DISPLAY_GAIN
from ninet.errors import ConfigError, DataError, ShapeError
from ninet.geometry import rescale_normals
from ninet.io.image import write_image
from ninet.viz.bars import colormap_rgb as _colormap
from ninet.viz.bars import error_legend, scale_bar_height
from ninet.viz.bars import scale_bar as _scale_bar
from ninet.viz.plot import PALETTE, font_scale, plot_curves, put_text, text_size

if TYPE_CHECKING:
    from ninet.io.prediction import Prediction

__all__ = [
    "KITTI_ERROR_COLORS",
    "KITTI_ERROR_THRESHOLDS",
    "NORMAL_DISPLAY_GAIN",
    "PALETTE",
    "colorize_confidence",
    "colorize_disparity",
    "colorize_error",
    "colorize_normals",
    "disparity_range",
    "label",
    "plot_curves",
    "prediction_panel",
    "prediction_pictures",
    "save_png",
    "scale_bar_height",
    "tile",
]

#: the upper bounds (px) of the error classes of the KITTI devkit's error image (``LC`` in
#: ``io_disp.h``, there divided by 3 px); the last class is ≥ 48 px
KITTI_ERROR_THRESHOLDS = np.array([0.1875, 0.375, 0.75, 1.5, 3.0, 6.0, 12.0, 24.0, 48.0])
#: the devkit's ten RGB colours, dark blue (< 0.1875 px) … dark red (≥ 48 px); white/yellow split at 3 px
KITTI_ERROR_COLORS = np.array(
    [[49, 54, 149], [69, 117, 180], [116, 173, 209], [171, 217, 233], [224, 243, 248],
     [254, 224, 144], [253, 174, 97], [244, 109, 67], [215, 48, 39], [165, 0, 38]], dtype=np.uint8,
)  # fmt: skip


def _array(value, name: str, shape: str) -> np.ndarray:
    """``value`` as a NumPy array checked against ``"H W"`` or ``"H W 3"``."""
    if hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().numpy()
    value = np.asarray(value)
    want = shape.split()
    if value.ndim != len(want) or (want[-1] == "3" and value.shape[-1] != 3) or 0 in value.shape:
        raise ShapeError(f"{name}: expected shape ({shape}), got {value.shape}")
    return value


def _mask(values: np.ndarray, valid, name: str = "valid") -> np.ndarray:
    """(H, W) bool: ``valid`` (None: all) and finite ``values`` (finite in every channel)."""
    finite = np.isfinite(values) if values.ndim == 2 else np.isfinite(values).all(axis=-1)
    if valid is None:
        return finite
    valid = _array(valid, name, "H W")
    if valid.shape != values.shape[:2]:
        raise ShapeError(f"{name}: expected shape {values.shape[:2]}, got {valid.shape}")
    return finite & valid.astype(bool)


def _ramp_u8(values: np.ndarray, top: float) -> np.ndarray:
    """0…top → 0…255 (rounded, clipped) as uint8; non-finite → 0."""
    scaled = np.nan_to_num(values.astype(np.float64) / top, nan=0.0, posinf=1.0, neginf=0.0)
    return np.round(np.clip(scaled, 0.0, 1.0) * 255.0).astype(np.uint8)


#: the percentile of the valid disparities that tops the colour range (a few outliers do not darken the rest)
RANGE_PERCENTILE = 99


def disparity_range(disparity, valid=None) -> float:
    """The top of the disparity colour range, pixels: the one scale rule of every disparity picture.

    Args:
        disparity: (H, W) float, pixels: the map shown, or the ground truth when a picture compares a
            prediction with it (both are then drawn on the ground truth's range).
        valid: (H, W) bool, or None for every finite pixel.

    Returns:
        The :data:`RANGE_PERCENTILE` th percentile of the valid values, at least 1 px (1 with none valid).

    Example:
        >>> disparity_range(np.arange(101, dtype=np.float32)[None])
        99.0
    """
    disparity = _array(disparity, "disparity", "H W")
    mask = _mask(disparity, valid)
    return max(1.0, float(np.percentile(disparity[mask], RANGE_PERCENTILE))) if mask.any() else 1.0


def colorize_disparity(
    disparity, valid=None, max_disp: float | None = None, scale_bar: bool = True, unit: str = "px"
) -> np.ndarray:
    """Disparity in the turbo colour map (``cv2.COLORMAP_TURBO``): 0 dark blue … ``max_disp`` dark red.

    Args:
        disparity: (H, W) float, pixels. Values are clipped to [0, max_disp].
        valid: (H, W) bool, or None for every finite pixel; invalid pixels are black (0, 0, 0).
        max_disp: the top of the range in pixels; None: :func:`disparity_range` of the valid values.
        scale_bar: append a colour bar below the image: the image's width, 3–6 labelled ticks.
        unit: written after the last tick label ("" for none).

    Returns:
        (H + scale_bar_height(W), W, 3) uint8 RGB with the bar, (H, W, 3) without. Pixel value d
        gets turbo entry round(255·d / max_disp).
    """
    disparity = _array(disparity, "disparity", "H W")
    mask = _mask(disparity, valid)
    if max_disp is None:
        max_disp = disparity_range(disparity, mask)
    if not max_disp > 0:
        raise ConfigError(f"max_disp: expected a positive number of pixels, got {max_disp}")
    image = _colormap(_ramp_u8(disparity, max_disp), cv2.COLORMAP_TURBO)
    image[~mask] = 0
    if scale_bar:
        image = np.concatenate((image, _scale_bar(image.shape[1], float(max_disp), cv2.COLORMAP_TURBO, unit)))
    return image


def colorize_normals(normals, valid=None, gain: float | None = None) -> np.ndarray:
    """A normal map: RGB = (n + 1) / 2 · 255, so R is x (right), G is y (down), B is z (towards the camera).

    Shown at a kernel gain (:func:`ninet.geometry.rescale_normals`): true-derivative normals
    (gain 1, as predictions and datasets hold them) tilt by atan(|∇d|), under 3° for most real surfaces
    (∂d/∂x ≈ d/f · tan θ, e.g. d/f = 0.03), so at gain 1 a scene's ground truth is one flat colour. The
    default :data:`NORMAL_DISPLAY_GAIN` (32, the authors' kernel: n ∝ (−32 ∂d/∂x, −32 ∂d/∂y, 1)) stands
    in for the camera frame's f / d where no calibration is at hand.

    Args:
        normals: (H, W, 3) float unit vectors (x, y, z) in ninet's convention (disparity-space
            normals with z ≥ 0, true-derivative, as :func:`ninet.data.normals.normals_from_disparity_np`
            returns); components are clipped to [-1, 1].
        valid: (H, W) bool, or None for every finite pixel; invalid pixels are black.
        gain: the kernel gain to show them at; None: :data:`NORMAL_DISPLAY_GAIN`; 1: as given
            (e.g. camera-frame normals).

    Returns:
        (H, W, 3) uint8 RGB; a fronto-parallel surface (0, 0, 1) is (128, 128, 255).
    """
    normals = _array(normals, "normals", "H W 3")
    mask = _mask(normals, valid)
    n = np.nan_to_num(normals.astype(np.float64))
    gain = NORMAL_DISPLAY_GAIN if gain is None else gain
    if gain != 1:
        n = rescale_normals(n, 1.0, gain)
    image = np.round((np.clip(n, -1.0, 1.0) + 1.0) * 127.5).astype(np.uint8)
    image[~mask] = 0
    return image


def colorize_error(error, valid=None, max_error: float | None = None, legend: bool = False) -> np.ndarray:
    """Absolute disparity error in the KITTI devkit's log colours (blue small … red large).

    Args:
        error: (H, W) float, |d_pred − d_gt| in pixels (the absolute value is taken).
        valid: (H, W) bool ground-truth mask, or None for every finite pixel; invalid pixels are black.
        max_error: None uses the devkit's classes as they are (:data:`KITTI_ERROR_THRESHOLDS`,
            < 0.1875 px … ≥ 48 px); a number scales every threshold by max_error / 48 so that errors of
            at least ``max_error`` pixels get the last (dark red) colour.
        legend: append the classes' legend below the image (:func:`ninet.viz.bars.error_legend`: each
            colour with its bounds in px).

    Returns:
        (H, W, 3) uint8 RGB, (H + scale_bar_height(W), W, 3) with the legend: a pixel with
        t_{i-1} ≤ error < t_i gets :data:`KITTI_ERROR_COLORS` [i].
    """
    error = _array(error, "error", "H W")
    mask = _mask(error, valid)
    thresholds = KITTI_ERROR_THRESHOLDS * (1.0 if max_error is None else float(max_error) / 48.0)
    if max_error is not None and not max_error > 0:
        raise ConfigError(f"max_error: expected a positive number of pixels, got {max_error}")
    classes = np.searchsorted(thresholds, np.abs(np.nan_to_num(error.astype(np.float64))), side="right")
    image = KITTI_ERROR_COLORS[classes]
    image[~mask] = 0
    if legend:
        image = np.concatenate((image, error_legend(image.shape[1], thresholds, KITTI_ERROR_COLORS)))
    return image


def colorize_confidence(confidence, valid=None, colormap: str = "inferno") -> np.ndarray:
    """Confidence in [0, 1] (clipped) in ``cv2.COLORMAP_INFERNO`` (black-purple … yellow) or grey.

    Args:
        confidence: (H, W) float, 0 (none) … 1 (certain).
        valid: (H, W) bool, or None for every finite pixel; invalid pixels are black.
        colormap: ``"inferno"`` or ``"grey"`` (value c → grey level round(255·c)).

    Returns:
        (H, W, 3) uint8 RGB.
    """
    confidence = _array(confidence, "confidence", "H W")
    mask = _mask(confidence, valid)
    u8 = _ramp_u8(confidence, 1.0)
    if colormap == "inferno":
        image = _colormap(u8, cv2.COLORMAP_INFERNO)
    elif colormap in ("grey", "gray"):
        image = np.repeat(u8[..., None], 3, axis=2)
    else:
        raise ConfigError(f"unknown colormap '{colormap}'; known colormaps: inferno, grey")
    image[~mask] = 0
    return image


def _rgb(image, name: str = "image") -> np.ndarray:
    """(H, W, 3) uint8 from an RGB or (H, W) greyscale uint8 image."""
    image = np.asarray(image.detach().cpu().numpy() if hasattr(image, "detach") else image)
    if image.dtype != np.uint8:
        raise ShapeError(f"{name}: expected uint8, got {image.dtype}")
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    return _array(image, name, "H W 3")


def label(image, text: str) -> np.ndarray:
    """``image`` with a white title strip above it, ``text`` in black, the font scaled to the width.

    Args:
        image: (H, W, 3) uint8 RGB or (H, W) uint8 grey.
        text: one line (clipped at the right edge if it is wider than the image).

    Returns:
        (H + strip, W, 3) uint8 RGB, strip = text height + margins (≥ 15 px).
    """
    image = _rgb(image)
    scale = font_scale(image.shape[1])
    _, th, tb = text_size("Ag", scale)
    margin = max(3, th // 3)
    strip = np.full((th + tb + 2 * margin, image.shape[1], 3), 255, np.uint8)
    put_text(strip, text, margin, margin + th, scale)
    return np.concatenate((strip, image))


def tile(
    images: Sequence,
    columns: int = 2,
    labels: Sequence[str | None] | None = None,
    pad: int = 4,
    width: int | None = None,
) -> np.ndarray:
    """A mosaic, row by row, of images resized to one width (aspect kept), on white.

    Args:
        images: (H_i, W_i, 3) uint8 RGB (or (H_i, W_i) grey) images of any sizes.
        columns: images per row (fewer if there are fewer images).
        labels: one title per image (None or "" for none), drawn by :func:`label` after resizing.
        pad: white pixels between cells and around the border.
        width: the common cell width; None is the widest image's width. Each image becomes
            (round(H_i · width / W_i), width).

    Returns:
        (Σ_rows max cell height + (rows + 1)·pad, columns·width + (columns + 1)·pad, 3) uint8 RGB;
        a cell shorter than its row's tallest sits at the top.
    """
    images = [_rgb(im, f"images[{i}]") for i, im in enumerate(images)]
    if not images:
        raise ConfigError("images: expected at least one image")
    if labels is not None and len(labels) != len(images):
        raise ConfigError(f"labels: expected one per image ({len(images)}), got {len(labels)}")
    if columns < 1 or pad < 0:
        raise ConfigError(f"columns must be ≥ 1 and pad ≥ 0, got columns={columns}, pad={pad}")
    width = int(width or max(im.shape[1] for im in images))
    cells = []
    for i, im in enumerate(images):
        h, w = im.shape[:2]
        if w != width:
            size = (width, max(1, round(h * width / w)))
            im = cv2.resize(im, size, interpolation=cv2.INTER_AREA if w > width else cv2.INTER_LINEAR)
        cells.append(label(im, labels[i]) if labels is not None and labels[i] else im)
    columns = min(columns, len(cells))
    rows = [cells[i : i + columns] for i in range(0, len(cells), columns)]
    heights = [max(c.shape[0] for c in row) for row in rows]
    out = np.full((sum(heights) + (len(rows) + 1) * pad, columns * width + (columns + 1) * pad, 3), 255, np.uint8)
    top = pad
    for row, height in zip(rows, heights):
        for j, cell in enumerate(row):
            left = pad + j * (width + pad)
            out[top : top + cell.shape[0], left : left + width] = cell
        top += height + pad
    return out


def save_png(path, image) -> Path:
    """Write an RGB (H, W, 3) or grey (H, W) uint8 image as PNG, creating parent folders.

    Returns:
        the path written, as a :class:`~pathlib.Path`.

    Written atomically (temporary file, then rename) by :func:`ninet.io.image.write_image`; a grey
    image is written as three equal channels.

    Raises:
        DataError: a path not ending in ``.png``, or a file that cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise DataError(f"{path}: save_png writes PNG files; give a path ending in .png")
    return write_image(path, _rgb(image))


def prediction_pictures(prediction: Prediction) -> dict[str, np.ndarray]:
    """The pictures of a prediction folder, for :func:`ninet.io.prediction.write_prediction`'s ``pictures``.

    Args:
        prediction: disparity (H, W) pixels, normals (H, W, 3) or None.

    Returns:
        ``{"disp.png": colorize_disparity(disparity)}`` (with its scale bar), plus
        ``"normals.png": colorize_normals(normals)`` when there are normals; uint8 RGB.
    """
    pictures = {"disp.png": colorize_disparity(prediction.disparity)}
    if prediction.normals is not None:
        pictures["normals.png"] = colorize_normals(prediction.normals)
    return pictures


def prediction_panel(
    left, disparity, normals=None, error=None, valid=None, max_disp: float | None = None, ground_truth=None
) -> np.ndarray:
    """The standard validation picture: a two-column labelled mosaic of the inputs and predictions.

    Args:
        left: (H, W, 3) uint8 RGB left image.
        disparity: (H, W) float predicted disparity, pixels; shown with its scale bar.
        normals: (H, W, 3) float predicted true-derivative (gain 1) unit normals, shown at
            :data:`~ninet.config.NORMAL_DISPLAY_GAIN` (:func:`colorize_normals`), or None to leave the cell out.
        error: (H, W) float |prediction − ground truth| in pixels, or None to leave the cell out; shown
            with the legend of its KITTI colour classes (px).
        valid: (H, W) bool ground-truth mask for the error map and ``ground_truth`` (the predictions are dense).
        max_disp: the disparity colour range in pixels; None: :func:`disparity_range` of ``ground_truth``
            where given (prediction and ground truth on one scale), else of ``disparity``.
        ground_truth: (H, W) float ground-truth disparity, pixels, or None to leave the cell out.

    Returns:
        uint8 RGB (see :func:`tile`): left | disparity, then normals | error where given; with
        ``ground_truth``: left | ground truth, disparity | error, normals.
    """
    left = _rgb(left, "left")
    size = left.shape[:2]
    disparity = _array(disparity, "disparity", "H W")
    if disparity.shape != size:
        raise ShapeError(f"disparity: expected shape {size} (the left image's), got {disparity.shape}")
    if ground_truth is not None:
        ground_truth = _array(ground_truth, "ground_truth", "H W")
        if ground_truth.shape != size:
            raise ShapeError(f"ground_truth: expected shape {size} (the left image's), got {ground_truth.shape}")
        max_disp = max_disp if max_disp is not None else disparity_range(ground_truth, valid)
    max_disp = max_disp if max_disp is not None else disparity_range(disparity)
    cells = {"left": left}
    if ground_truth is not None:
        cells["ground truth"] = colorize_disparity(ground_truth, valid, max_disp=max_disp)
    cells["disparity"] = colorize_disparity(disparity, max_disp=max_disp)
    extra = {}
    if normals is not None:
        normals = _array(normals, "normals", "H W 3")
        if normals.shape[:2] != size:
            raise ShapeError(f"normals: expected shape {(*size, 3)}, got {normals.shape}")
        extra["normals (RGB = xyz)"] = colorize_normals(normals)
    if error is not None:
        error = _array(error, "error", "H W")
        if error.shape != size:
            raise ShapeError(f"error: expected shape {size}, got {error.shape}")
        extra["error px (KITTI colours)"] = colorize_error(error, valid, legend=True)
    if ground_truth is not None:  # the error beside the prediction, the normals last
        extra = dict(sorted(extra.items(), key=lambda item: not item[0].startswith("error")))
    cells.update(extra)
    return tile(list(cells.values()), columns=2, labels=list(cells))
