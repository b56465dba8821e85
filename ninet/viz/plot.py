"""Line charts drawn with NumPy + OpenCV (no matplotlib), and the text helpers :mod:`ninet.viz` shares.

:func:`plot_curves` returns an RGB uint8 image (H, W, 3): axes with 4–8 "nice" ticks
(1/2/5·10^k), grid lines, axis labels, a title, a legend with one colour per series, anti-aliased
lines, and an optional log-scale y axis. Every function here is re-exported by :mod:`ninet.viz`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from ninet.errors import ConfigError

#: the font every picture uses
FONT = cv2.FONT_HERSHEY_SIMPLEX

#: series colours (RGB), matplotlib's "tab10"
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)  # fmt: skip

_BLACK, _GREY, _GRID = (0, 0, 0), (150, 150, 150), (228, 228, 228)


def font_scale(width: int) -> float:
    """The cv2 font scale for text on a picture ``width`` pixels wide: ≥ 0.4 (≈ 9 px high) at any width,
    growing linearly (≈ 1/60 of the width in text height) so labels stay legible from 200 to 3000 px."""
    return max(0.4, width / 1400.0)


def thickness(scale: float) -> int:
    """The stroke width in pixels that goes with a font ``scale``."""
    return max(1, round(1.6 * scale))


def text_size(text: str, scale: float) -> tuple[int, int, int]:
    """(width, height above the baseline, depth below it) of ``text`` in pixels."""
    (w, h), base = cv2.getTextSize(text, FONT, scale, thickness(scale))
    return w, h, base


def put_text(image: np.ndarray, text: str, x: int, y: int, scale: float, color=_BLACK) -> None:
    """Draw ``text`` in place with its baseline's left end at (x, y), anti-aliased."""
    cv2.putText(image, text, (int(x), int(y)), FONT, scale, color, thickness(scale), cv2.LINE_AA)


def _format(values: Sequence[float], step: float) -> list[str]:
    """Tick labels with as many decimals as ``step`` needs ("0", "0.5", "1e+06")."""
    if step >= 1e5 or step < 1e-4:
        return [f"{v + 0.0:g}" for v in values]
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return [f"{v + 0.0:.{decimals}f}" for v in values]


def nice_steps(span: float):
    """Candidate tick steps 1/2/5·10^k, increasing, from about span/100 upwards (an endless generator)."""
    k = math.floor(math.log10(span)) - 2 if span > 0 and math.isfinite(span) else 0
    while True:
        for m in (1.0, 2.0, 5.0):
            yield m * 10.0**k
        k += 1


def nice_ticks(lo: float, hi: float, min_ticks: int = 4, max_ticks: int = 8) -> tuple[float, float, list[float]]:
    """Axis limits widened to multiples of a 1/2/5·10^k step, and the ticks between them.

    Returns:
        (axis_lo, axis_hi, ticks) with ``min_ticks`` ≤ len(ticks) ≤ ``max_ticks`` (4–8 by default) and
        ``axis_lo ≤ lo``, ``hi ≤ axis_hi``. An empty range (lo == hi) is widened first.
    """
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        pad = abs(lo) * 0.1 if lo != 0 else 1.0
        lo, hi = lo - pad, hi + pad
    for step in nice_steps(hi - lo):
        first, last = math.floor(lo / step + 1e-9), math.ceil(hi / step - 1e-9)
        if min_ticks - 1 <= last - first <= max_ticks - 1:
            ticks = [float(f"{i * step:.12g}") for i in range(first, last + 1)]
            return ticks[0], ticks[-1], ticks
        if last - first < min_ticks - 1:  # unreachable with 1/2/5 steps and 4–8 ticks; be safe
            break
    return lo, hi, [lo, hi]


def log_ticks(lo: float, hi: float) -> tuple[float, float, list[float], list[str]]:
    """Log-axis limits at powers of ten around [lo, hi] (both > 0), ticks and their labels.

    Two decades or fewer get 1, 2, 5 ×10^k ticks (4–7 of them); more get every decade, or every
    n-th so that there are at most 8.
    """
    k_lo, k_hi = math.floor(math.log10(lo) + 1e-9), math.ceil(math.log10(hi) - 1e-9)
    k_hi = max(k_hi, k_lo + 1)
    if k_hi - k_lo <= 2:
        ticks = [m * 10.0**k for k in range(k_lo, k_hi) for m in (1, 2, 5)] + [10.0**k_hi]
    else:
        stride = math.ceil((k_hi - k_lo) / 7)
        k_hi = k_lo + stride * math.ceil((k_hi - k_lo) / stride)
        ticks = [10.0**k for k in range(k_lo, k_hi + 1, stride)]
    labels = []
    for v in ticks:
        k = math.floor(math.log10(v) + 1e-9)
        m = round(v / 10.0**k)
        labels.append(f"{v:g}" if -3 <= k <= 4 else (f"1e{k}" if m == 1 else f"{m}e{k}"))
    return ticks[0], ticks[-1], ticks, labels


def _finite_points(xs, ys, log_y: bool) -> np.ndarray:
    """(N, 2) float64 of the finite (x, y) pairs (y > 0 on a log axis); unequal lengths are cut to the shorter."""
    x = np.asarray(xs, dtype=np.float64).reshape(-1)
    y = np.asarray(ys, dtype=np.float64).reshape(-1)
    n = min(len(x), len(y))
    x, y = x[:n], y[:n]
    keep = np.isfinite(x) & np.isfinite(y)
    if log_y:
        keep &= y > 0
    return np.stack((x[keep], y[keep]), axis=1)


def _vertical_text(text: str, scale: float) -> np.ndarray:
    """``text`` drawn black on white and turned 90° anticlockwise (reads bottom to top)."""
    w, h, base = text_size(text, scale)
    strip = np.full((h + base + 4, w + 4, 3), 255, np.uint8)
    put_text(strip, text, 2, h + 2, scale)
    return np.ascontiguousarray(np.rot90(strip))


def plot_curves(
    series: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    title: str = "",
    xlabel: str = "step",
    ylabel: str = "",
    log_y: bool = False,
    size: tuple[int, int] = (480, 800),
) -> np.ndarray:
    """A line chart of named (xs, ys) series, e.g. training losses against the step.

    Args:
        series: ``{name: (xs, ys)}``, sequences of numbers in data units; lengths may differ between
            series (a series' xs and ys are cut to the shorter). NaN/±inf points are skipped (the
            line joins the finite neighbours), and so are y ≤ 0 when ``log_y``. A series left with
            one point is drawn as a dot, one with none is only listed in the legend.
        title, xlabel, ylabel: text above the chart and along its axes ("" for none).
        log_y: a base-10 logarithmic y axis with ticks at 1/2/5·10^k or at decades.
        size: (height, width) of the picture in pixels.

    Returns:
        (height, width, 3) uint8 RGB, white background. Series ``i`` is drawn in ``PALETTE[i % 10]``.
        An empty mapping, a single point or all-equal values still give a chart (a constant is
        centred in a widened range; no data at all gives the range 0…1 and the words "no data").
    """
    height, width = int(size[0]), int(size[1])
    if height < 60 or width < 80:
        raise ConfigError(f"size: expected at least (60, 80) pixels, got {size}")
    canvas = np.full((height, width, 3), 255, np.uint8)
    points = {name: _finite_points(xs, ys, log_y) for name, (xs, ys) in series.items()}
    stacked = np.concatenate([p for p in points.values()] + [np.zeros((0, 2))])
    scale = max(0.4, min(width, 1.6 * height) / 1600.0)
    _, th, tb = text_size("0123456789", scale)
    pad, tick = max(4, th // 2), max(3, th // 3)

    # axes: limits widened to ticks
    if len(stacked):
        xlo, xhi, xticks = nice_ticks(float(stacked[:, 0].min()), float(stacked[:, 0].max()))
    else:
        xlo, xhi, xticks = nice_ticks(0.0, 1.0)
    xlabels = _format(xticks, xticks[1] - xticks[0])
    if log_y:
        ylo, yhi, yticks, ylabels = log_ticks(
            *((stacked[:, 1].min(), stacked[:, 1].max()) if len(stacked) else (1.0, 10.0))
        )
        ty = np.log10
    else:
        ylo, yhi, yticks = nice_ticks(
            *((float(stacked[:, 1].min()), float(stacked[:, 1].max())) if len(stacked) else (0.0, 1.0))
        )
        ylabels = _format(yticks, yticks[1] - yticks[0])
        ty = np.asarray
    t_lo, t_hi = float(ty(ylo)), float(ty(yhi))

    # layout: the plot rectangle [x0, x1] × [y0, y1] inside the margins
    ylabel_img = _vertical_text(ylabel, scale) if ylabel else None
    x0 = pad + (ylabel_img.shape[1] + pad if ylabel_img is not None else 0)
    x0 += max(text_size(s, scale)[0] for s in ylabels) + tick + pad
    x1 = width - 1 - max(pad, text_size(xlabels[-1], scale)[0] // 2 + 2)
    y0 = pad + th // 2 + (th + tb + pad if title else 0)
    y1 = height - 1 - (tick + pad + th + tb + (th + tb + pad if xlabel else 0) + pad // 2)
    if x1 - x0 < 20 or y1 - y0 < 20:
        raise ConfigError(f"size: {size} leaves no room for the plot area")

    def to_px(p: np.ndarray) -> np.ndarray:
        u = x0 + (p[:, 0] - xlo) / (xhi - xlo) * (x1 - x0)
        v = y1 - (ty(p[:, 1]) - t_lo) / (t_hi - t_lo) * (y1 - y0)
        return np.stack((u, v), axis=1)

    # grid, frame, ticks, tick labels
    for xv, s in zip(xticks, xlabels):
        u = round(x0 + (xv - xlo) / (xhi - xlo) * (x1 - x0))
        cv2.line(canvas, (u, y0), (u, y1), _GRID, 1)
        cv2.line(canvas, (u, y1), (u, y1 + tick), _BLACK, 1)
        w = text_size(s, scale)[0]
        put_text(canvas, s, min(max(u - w // 2, 0), width - w), y1 + tick + pad // 2 + th, scale)
    for yv, s in zip(yticks, ylabels):
        v = round(y1 - (float(ty(yv)) - t_lo) / (t_hi - t_lo) * (y1 - y0))
        cv2.line(canvas, (x0, v), (x1, v), _GRID, 1)
        cv2.line(canvas, (x0 - tick, v), (x0, v), _BLACK, 1)
        w = text_size(s, scale)[0]
        put_text(canvas, s, x0 - tick - pad // 2 - w, v + th // 2, scale)
    cv2.rectangle(canvas, (x0, y0), (x1, y1), _BLACK, 1)
    if title:
        w = text_size(title, scale)[0]
        put_text(canvas, title, max(0, (x0 + x1 - w) // 2), pad + th, scale)
    if xlabel:
        w = text_size(xlabel, scale)[0]
        put_text(canvas, xlabel, max(0, (x0 + x1 - w) // 2), height - 1 - pad // 2 - tb, scale)
    if ylabel_img is not None:
        h_img, w_img = ylabel_img.shape[:2]
        top = max(0, min(height - h_img, (y0 + y1 - h_img) // 2))
        canvas[top : top + h_img, pad : pad + w_img] = ylabel_img[: height - top]
    if not len(stacked):
        w = text_size("no data", scale)[0]
        put_text(canvas, "no data", (x0 + x1 - w) // 2, (y0 + y1 + th) // 2, scale, _GREY)

    # the series: anti-aliased polylines at 1/16-pixel precision, a dot for a lone point
    line_w = max(2, round(3 * scale))
    occupied = np.zeros((height, width), np.uint8)
    for i, p in enumerate(points.values()):
        if not len(p):
            continue
        color = PALETTE[i % len(PALETTE)]
        px = to_px(p)
        if len(p) == 1:
            cv2.circle(canvas, (round(px[0, 0]), round(px[0, 1])), line_w + 1, color, -1, cv2.LINE_AA)
            cv2.circle(occupied, (round(px[0, 0]), round(px[0, 1])), line_w + 1, 1, -1)
            continue
        fixed = np.round(px * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [fixed], False, color, line_w, cv2.LINE_AA, shift=4)
        cv2.polylines(occupied, [fixed], False, 1, line_w, cv2.LINE_8, shift=4)

    if points:
        _legend(canvas, occupied, list(points), (x0, y0, x1, y1), scale, line_w)
    return canvas


def _legend(canvas: np.ndarray, occupied: np.ndarray, names: list[str], box, scale: float, line_w: int) -> None:
    """Draw the legend in the plot corner that hides the fewest line pixels."""
    x0, y0, x1, y1 = box
    _, th, tb = text_size("Ag", scale)
    pad, sample = max(3, th // 2), 2 * th + 4
    row = th + tb + pad
    w = pad + sample + pad + max(text_size(n, scale)[0] for n in names) + pad
    h = pad + row * len(names)
    w, h = min(w, x1 - x0 - 2), min(h, y1 - y0 - 2)
    corners = [(x1 - 1 - w, y0 + 1), (x0 + 1, y0 + 1), (x1 - 1 - w, y1 - 1 - h), (x0 + 1, y1 - 1 - h)]
    left, top = min(corners, key=lambda c: int(occupied[c[1] : c[1] + h, c[0] : c[0] + w].sum()))
    canvas[top : top + h, left : left + w] = 255
    cv2.rectangle(canvas, (left, top), (left + w - 1, top + h - 1), _GREY, 1)
    for i, name in enumerate(names):
        base = top + pad + i * row + th
        if base + tb > top + h:
            break
        mid = base - th // 2
        color = PALETTE[i % len(PALETTE)]
        cv2.line(canvas, (left + pad, mid), (left + pad + sample, mid), color, line_w, cv2.LINE_AA)
        put_text(canvas, name, left + 2 * pad + sample, base, scale)
