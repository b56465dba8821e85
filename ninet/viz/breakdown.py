"""The picture of ``ninet eval --breakdown``: example error maps of each method, and bar charts of where the errors are.

:func:`bar_chart` draws grouped bars (NumPy + OpenCV, like :func:`ninet.viz.plot.plot_curves`);
:func:`breakdown_picture` puts together, from the breakdown objects of
:meth:`ninet.eval.breakdown.BreakdownAccumulator.compute` (plain dicts: viz knows nothing of eval):

- one row per example image: left | ground truth | each method's disparity (all on the ground truth's
  colour range, :func:`ninet.viz.images.disparity_range`) | each method's error (KITTI colours, legend);
- four charts: bad-2 per ground-truth disparity bin, bad-2 per region, the share of pixels per |error|
  bin, and the share of pixels per disparity bin for the ground truth and each method's prediction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from ninet.viz.images import colorize_disparity, colorize_error, disparity_range, tile
from ninet.viz.plot import PALETTE, font_scale, nice_ticks, put_text, text_size

_BLACK, _GRID = (0, 0, 0), (228, 228, 228)
#: the width of a breakdown picture, pixels, and the height an example cell aims at
PICTURE_WIDTH = 1800
CELL_HEIGHT = 200


def bar_chart(
    groups: Sequence[str],
    series: Mapping[str, Sequence[float | None]],
    title: str = "",
    ylabel: str = "",
    size: tuple[int, int] = (420, 900),
    values: bool = True,
    colors: Mapping[str, tuple[int, int, int]] | None = None,
) -> np.ndarray:
    """Grouped vertical bars: one group per label in ``groups``, one bar per series in each.

    Args:
        groups: the group labels, written under the x axis.
        series: ``{name: one value per group}``, data units; None or NaN draws no bar (and "–").
        title: above the chart; ``ylabel`` written above the y axis.
        size: (height, width) of the picture, pixels.
        values: write each bar's value above it (0 decimals at ≥ 10, else 1).
        colors: ``{name: RGB}`` for some series; the others: series ``i`` in ``PALETTE[i % 10]``.

    Returns:
        (height, width, 3) uint8 RGB on white, a legend at the top right.
    """
    palette = [(colors or {}).get(name, PALETTE[i % len(PALETTE)]) for i, name in enumerate(series)]
    height, width = int(size[0]), int(size[1])
    canvas = np.full((height, width, 3), 255, np.uint8)
    numbers = [float(v) for vs in series.values() for v in vs if v is not None and np.isfinite(v)]
    top_value = max(numbers + [0.0])
    scale = max(0.4, min(width, 1.6 * height) / 1600.0)
    small = 0.8 * scale
    _, th, tb = text_size("0123456789", scale)
    pad, tick = max(4, th // 2), max(3, th // 3)
    lo, hi, ticks = nice_ticks(0.0, top_value * 1.08 if top_value > 0 else 1.0)
    step = ticks[1] - ticks[0]
    tick_labels = [f"{t:g}" if step >= 1 else f"{t:.1f}" for t in ticks]
    x0 = pad + max(text_size(s, scale)[0] for s in tick_labels) + tick + pad
    x1 = width - 1 - pad
    y0 = pad + 2 * (th + tb + pad)
    y1 = height - 1 - (tick + pad + th + tb + pad)
    for t, s in zip(ticks, tick_labels):
        v = round(y1 - (t - lo) / (hi - lo) * (y1 - y0))
        cv2.line(canvas, (x0, v), (x1, v), _GRID, 1)
        cv2.line(canvas, (x0 - tick, v), (x0, v), _BLACK, 1)
        put_text(canvas, s, x0 - tick - pad // 2 - text_size(s, scale)[0], v + th // 2, scale)
    cv2.rectangle(canvas, (x0, y0), (x1, y1), _BLACK, 1)
    n_groups, n_series = max(1, len(groups)), max(1, len(series))
    group_w = (x1 - x0) / n_groups
    bar_w = 0.8 * group_w / n_series
    for g, name in enumerate(groups):
        centre = x0 + (g + 0.5) * group_w
        w = text_size(name, scale)[0]
        put_text(canvas, name, round(centre - w / 2), y1 + tick + pad // 2 + th, scale)
        for s, vs in enumerate(series.values()):
            left = round(centre - 0.4 * group_w + s * bar_w)
            right = max(left + 1, round(centre - 0.4 * group_w + (s + 1) * bar_w) - 1)
            v = vs[g] if g < len(vs) else None
            ok = v is not None and np.isfinite(v)
            if ok:
                v_px = round(y1 - (float(v) - lo) / (hi - lo) * (y1 - y0))
                cv2.rectangle(canvas, (left, v_px), (right, y1 - 1), palette[s], -1)
            else:
                v_px = y1
            if values and not (ok and abs(v) < 0.05):  # no label on an empty bar
                text = "-" if not ok else (f"{v:.0f}" if abs(v) >= 10 else f"{v:.1f}")
                tw, _, _ = text_size(text, small)
                if tw <= right - left:  # over its own bar only: neighbours touch
                    put_text(canvas, text, round((left + right - tw) / 2), v_px - 3, small)
    if title:
        put_text(canvas, title, x0, pad + th, scale)
    if ylabel:
        put_text(canvas, ylabel, x0, pad + 2 * th + tb + pad, scale * 0.85)
    # legend, top right, above the plot
    x = x1
    for s, name in reversed(list(enumerate(series))):
        w = text_size(name, scale)[0]
        x -= w
        put_text(canvas, name, x, pad + th, scale)
        x -= th + pad // 2
        cv2.rectangle(canvas, (x, pad), (x + th, pad + th), palette[s], -1)
        x -= 2 * pad
    return canvas


def _range_labels(edges: Sequence[float]) -> list[str]:
    """The labels of the histogram bins of lower bounds ``edges`` (0 first): "<0.25", "0.25-0.5", …, ">=128"."""
    inner = [f"{lo:g}-{hi:g}" for lo, hi in zip(edges[1:-1], edges[2:])]
    return [f"<{edges[1]:g}", *inner, f">={edges[-1]:g}"]


def _shares(counts: Sequence[int]) -> list[float | None]:
    """Counts → percent of their total (None for all if the total is 0)."""
    total = float(sum(counts))
    return [100.0 * c / total if total else None for c in counts]


def _trimmed(
    labels: list[str], series: dict[str, list[float | None]]
) -> tuple[list[str], dict[str, list[float | None]]]:
    """Histogram bins without the leading and trailing ones that are empty in every series (wider bars)."""
    used = [i for i in range(len(labels)) if any(vs[i] for vs in series.values())]
    if not used:
        return labels, series
    keep = slice(used[0], used[-1] + 1)
    return labels[keep], {name: vs[keep] for name, vs in series.items()}


def _colors(methods: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """One colour per method (the first blue, the second orange, …) and grey for the ground truth, in every chart."""
    return {"ground truth": PALETTE[7], **{m: PALETTE[i % 7] for i, m in enumerate(methods)}}


def breakdown_charts(breakdowns: Mapping[str, Mapping[str, Any]], width: int = 900) -> list[np.ndarray]:
    """The four charts of :func:`breakdown_picture` (module docstring), each (≈ 0.45·width, width, 3) uint8 RGB.

    Args:
        breakdowns: ``{method: breakdown}`` (:meth:`ninet.eval.breakdown.BreakdownAccumulator.compute`).
        width: of each chart, pixels.
    """
    methods = list(breakdowns)
    colors = _colors(methods)
    first = breakdowns[methods[0]]
    size = (round(0.45 * width), width)
    bins, regions = list(first["bins"]), list(first["regions"])
    bad2_bins = {m: [b["bins"].get(n, {}).get("bad2") for n in bins] for m, b in breakdowns.items()}
    bad2_regions = {m: [b["regions"].get(n, {}).get("bad2") for n in regions] for m, b in breakdowns.items()}
    shares = [(n, first["bins"][n]["share"]) for n in bins]
    share_line = "pixels: " + ", ".join(f"{n} {share:.0f}%" for n, share in shares if share is not None)
    charts = [
        bar_chart(bins, bad2_bins, "bad-2 % by ground-truth disparity (px)", share_line, size, colors=colors),
        bar_chart([n.replace("_", " ") for n in regions], bad2_regions, "bad-2 % by region", "", size, colors=colors),
    ]
    edges = first["error_histogram"]["edges"]
    errors = {m: _shares(b["error_histogram"]["counts"]) for m, b in breakdowns.items()}
    charts.append(
        bar_chart(*_trimmed(_range_labels(edges), errors), "% of pixels by |error| (px)", "", size, colors=colors)
    )
    edges = first["disparity_histogram"]["edges"]
    disparities = {"ground truth": _shares(first["disparity_histogram"]["gt"])}
    disparities.update({m: _shares(b["disparity_histogram"]["pred"]) for m, b in breakdowns.items()})
    fits = "; ".join(
        f"{m}: pred = {b['fit']['a']:.2f} gt {b['fit']['b']:+.1f}"
        for m, b in breakdowns.items()
        if b["fit"]["a"] is not None
    )
    groups, bars = _trimmed(_range_labels(edges), disparities)
    charts.append(bar_chart(groups, bars, "% of pixels by disparity (px)", fits, size, colors=colors))
    return charts


def example_row(
    example: Any, methods: Sequence[str], width: int = PICTURE_WIDTH, cell_height: int = CELL_HEIGHT
) -> np.ndarray:
    """One example: its name, then left | ground truth | each method's disparity | each method's error.

    Args:
        example: with ``name``, ``left`` (H, W, 3) uint8, ``gt`` (H, W) px, ``valid`` (H, W) bool and
            ``pred`` ``{method: (H, W) px}`` (:class:`ninet.eval.breakdown.Example`).
        methods: the methods to show, in order (those missing from ``example.pred`` are left out).
        width: of the whole mosaic, pixels.
        cell_height: the columns are chosen so that the images are closest to this many pixels high.

    Returns:
        (H, width, 3) uint8 RGB: a line with the name, then the labelled cells (:func:`ninet.viz.images.tile`,
        full rows), disparities on the ground truth's range, errors in the KITTI classes with their legend.
    """
    shown = [m for m in methods if m in example.pred]
    top = disparity_range(example.gt, example.valid)
    cells = [example.left, colorize_disparity(example.gt, example.valid, max_disp=top)]
    names = ["left", "ground truth"]
    for m in shown:
        cells.append(colorize_disparity(example.pred[m], max_disp=top))
        names.append(f"{m} disparity")
    for m in shown:
        error = np.abs(example.pred[m] - example.gt)
        cells.append(colorize_error(error, example.valid, legend=True))
        names.append(f"{m} error")
    h, w = example.gt.shape
    cell_width = lambda c: (width - 4) // c - 4  # noqa: E731 (tile's layout: 4 px between and around the cells)
    full_rows = {math.ceil(len(cells) / rows) for rows in range(1, len(cells) + 1)}  # 6 cells: 6, 3, 2 or 1 a row
    columns = min(full_rows, key=lambda c: abs(math.log(max(cell_width(c), 1) * h / w / cell_height)))
    mosaic = tile(cells, columns=columns, labels=names, width=cell_width(columns))
    return np.concatenate((_text_line(example.name, width), _fit(mosaic, width)))


def _text_line(text: str, width: int) -> np.ndarray:
    """(h, width, 3) white strip with ``text`` in black, a small font for the width."""
    scale = font_scale(width) * 0.6
    _, th, tb = text_size("Ag", scale)
    strip = np.full((th + tb + 2 * max(3, th // 3), width, 3), 255, np.uint8)
    put_text(strip, text, 4, max(3, th // 3) + th, scale)
    return strip


def _fit(part: np.ndarray, width: int) -> np.ndarray:
    """``part`` cut or padded with white on the right to ``width`` columns."""
    if part.shape[1] < width:
        part = np.concatenate((part, np.full((part.shape[0], width - part.shape[1], 3), 255, np.uint8)), axis=1)
    return part[:, :width]


def breakdown_picture(
    title: str,
    breakdowns: Mapping[str, Mapping[str, Any]],
    examples: Sequence[Any],
    width: int = PICTURE_WIDTH,
    cell_height: int = CELL_HEIGHT,
) -> np.ndarray:
    """The whole picture: a title, one :func:`example_row` per example, then the :func:`breakdown_charts` two by two.

    Args:
        title: the first line (e.g. the spec and the methods).
        breakdowns: ``{method: breakdown}``, in the order the methods are shown.
        examples: :class:`ninet.eval.breakdown.Example` objects (any number, also none).
        width: of the picture, pixels; ``cell_height``: see :func:`example_row`.

    Returns:
        (H, width, 3) uint8 RGB on white.
    """
    methods = list(breakdowns)
    rows = [example_row(e, methods, width, cell_height) for e in examples]
    charts = tile(breakdown_charts(breakdowns, width=(width - 12) // 2), columns=2)
    return np.concatenate((_text_line(title, width), *rows, _fit(charts, width)))
