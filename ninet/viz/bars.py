"""Scale bars and legends drawn under the colour maps of :mod:`ninet.viz.images`: a labelled gradient
for continuous maps (disparity, confidence), labelled colour classes for the KITTI error map.

Each returns an (h, W, 3) RGB uint8 strip on white, as wide as the image it goes under, with tick
labels that never overlap at that width (fewer ticks on a narrow image).
"""

from __future__ import annotations

from itertools import pairwise

import cv2
import numpy as np

from ninet.viz.plot import font_scale, nice_steps, put_text, text_size


def colormap_rgb(u8: np.ndarray, colormap: int) -> np.ndarray:
    """(H, W) uint8 → (H, W, 3) RGB uint8 through an OpenCV colour map (which returns BGR)."""
    return cv2.cvtColor(cv2.applyColorMap(u8, colormap), cv2.COLOR_BGR2RGB)


def _bar_ticks(top: float, width: int, scale: float, unit: str) -> tuple[list[float], list[str]]:
    """3–6 ticks 0, s, 2s, … ≤ top (s = 1/2/5·10^k) whose labels do not overlap at this width."""
    chosen = None
    for step in nice_steps(top):
        count = int(np.floor(top / step + 1e-9)) + 1
        if count > 6:
            continue
        if count < 3:
            break
        values = [i * step for i in range(count)]
        decimals = max(0, -int(np.floor(np.log10(step) + 1e-9)))
        labels = [f"{v:.{decimals}f}" for v in values]
        labels[-1] += f" {unit}" if unit else ""
        chosen = chosen or (values, labels)
        spans = [_label_span(s, v / top * (width - 1), width, scale, unit) for v, s in zip(values, labels)]
        if all(a[1] + 4 <= b[0] for a, b in pairwise(spans)):
            return values, labels
    return chosen  # the labels overlap even at 3 ticks (an image a few dozen pixels wide)


def _label_span(text: str, x: float, width: int, scale: float, unit: str = "") -> tuple[int, int]:
    """The columns [left, right) a tick label takes: its number centred at ``x`` (a trailing
    `` unit`` hangs to the right), shifted to stay inside the image."""
    w = text_size(text, scale)[0]
    number = text[: -len(unit) - 1] if unit and text.endswith(" " + unit) else text
    left = int(min(max(round(x - text_size(number, scale)[0] / 2), 0), max(width - w, 0)))
    return left, left + w


def _bar_layout(width: int) -> tuple[float, int, int, int, int]:
    """(font scale, gap, gradient height, tick length, total height) of a scale bar this wide."""
    scale = font_scale(width)
    _, th, tb = text_size("0123456789", scale)
    gap, grad, tick = max(3, th // 2), max(6, th), max(3, th // 3)
    return scale, gap, grad, tick, gap + grad + tick + gap // 2 + th + tb + gap


def scale_bar_height(width: int) -> int:
    """The rows :func:`colorize_disparity` adds below an image ``width`` pixels wide for its scale bar."""
    return _bar_layout(width)[-1]


def scale_bar(width: int, top: float, colormap: int, unit: str) -> np.ndarray:
    """(scale_bar_height(width), width, 3) RGB: a 0…top colour gradient, tick marks and labels on white."""
    scale, gap, grad, tick, height = _bar_layout(width)
    bar = np.full((height, width, 3), 255, np.uint8)
    ramp = np.round(np.linspace(0.0, 255.0, width)).astype(np.uint8)[None]
    bar[gap : gap + grad] = colormap_rgb(ramp, colormap)
    values, labels = _bar_ticks(top, width, scale, unit)
    _, th, _ = text_size("0", scale)
    for v, s in zip(values, labels):
        x = round(v / top * (width - 1))
        cv2.line(bar, (x, gap + grad), (x, gap + grad + tick - 1), (0, 0, 0), max(1, round(scale)))
        put_text(bar, s, _label_span(s, x, width, scale, unit)[0], gap + grad + tick + gap // 2 + th, scale)
    return bar


def _threshold_text(value: float) -> str:
    """0.1875 → "0.19", 1.5 → "1.5", 3.0 → "3": two significant digits, no trailing zeros."""
    return f"{value:.2g}" if value < 1 else f"{value:g}"


def error_legend(width: int, thresholds: np.ndarray, colors: np.ndarray, unit: str = "px") -> np.ndarray:
    """(scale_bar_height(width), width, 3) RGB: one swatch per error class, the class bounds labelled.

    Args:
        width: the image's width, pixels.
        thresholds: (K,) increasing class bounds (e.g. KITTI's 0.1875 … 48 px).
        colors: (K + 1, 3) uint8 RGB, the class colours, smallest errors first.
        unit: written after the last label.

    Returns:
        The legend: K + 1 equal swatches, a tick at each bound; labels at every bound that fits (every
        second, third, … on narrow images, the largest bound always).
    """
    scale, gap, grad, tick, height = _bar_layout(width)
    bar = np.full((height, width, 3), 255, np.uint8)
    classes = len(colors)
    edges = np.round(np.linspace(0, width, classes + 1)).astype(int)
    for i, color in enumerate(colors):
        bar[gap : gap + grad, edges[i] : edges[i + 1]] = color
    _, th, _ = text_size("0", scale)
    labels = [_threshold_text(float(t)) for t in thresholds]
    labels[-1] += f" {unit}" if unit else ""
    xs = [int(edges[i + 1]) for i in range(len(thresholds))]
    for step in range(1, len(labels) + 1):
        shown = list(range(len(labels) - 1, -1, -step))[::-1]  # counted back from the largest bound
        spans = [_label_span(labels[i], xs[i], width, scale, unit) for i in shown]
        if all(a[1] + 4 <= b[0] for a, b in pairwise(spans)):
            break
    for i, x in enumerate(xs):
        x = min(x, width - 1)
        cv2.line(bar, (x, gap + grad), (x, gap + grad + tick - 1), (0, 0, 0), max(1, round(scale)))
    for i in shown:
        put_text(bar, labels[i], _label_span(labels[i], xs[i], width, scale, unit)[0], gap + grad + tick + gap // 2 + th, scale)
    return bar
