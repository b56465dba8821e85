"""Tiled prediction: a pair too large for the memory runs as overlapping tiles whose centres are stitched.

The network is fully convolutional, so a tile that carries enough context around the pixels it fills
predicts them (almost) as the whole image does. For stereo a left pixel at column x matches the right
view at x − d, 0 ≤ d ≤ ``max_disp``, so both views are cropped at the **same** columns (disparity is
invariant to a common crop: d = x_L − x_R) and the crop reaches ``max_disp`` + context further left
than the pixels it fills, context elsewhere. Crops start at multiples of the network's input multiple
(64), so each tile sees the image on the same sampling grid as the whole-image pass.

The plan (:func:`plan_tiles`) compares the memory estimate of :mod:`ninet.predict.memory` with what the
machine has: ``"auto"`` tiles only when the whole pair would not fit, ``"off"`` never tiles,
``(H, W)`` forces tiles of that core size; each refuses, naming the size and the estimate, when even
that cannot fit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ninet.errors import ConfigError, DataError
from ninet.io.prediction import Prediction
from ninet.predict.memory import HEADROOM, forward_bytes, full_size_bytes, gigabytes

#: context around a tile's pixels, full-resolution px (the left side adds ``max_disp``). Measured with the
#: bundled model on KITTI 2015 000000_10 (1242×375, bf16), tiled against untiled: a cut changes the
#: prediction by 1–4 px within 64 px of it and ≈0.2–0.4 px even 400 px away (the U-Net reaches 1/64, so
#: the receptive field spans the image); two 640×384 tiles differ by a mean 0.17 px (3.6 % of pixels
#: > 1 px) with 128 px of context, 0.14 px (2.4 %) with 192 px
CONTEXT_PX = 192
#: the smallest tile core, and the grid tiles and crops are aligned to (the network's input multiple)
ALIGN = 64


def parse_tile(text: str | tuple[int, int]) -> str | tuple[int, int]:
    """``"auto"``, ``"off"`` or ``"HxW"`` (e.g. ``"512x1024"``, both ≥ 64) → "auto", "off" or (H, W).

    Raises:
        ConfigError: anything else.
    """
    if isinstance(text, tuple):
        height, width = text
    elif text in ("auto", "off"):
        return text
    else:
        try:
            height, width = (int(v) for v in str(text).lower().split("x"))
        except ValueError:
            raise ConfigError(f"--tile {text}: expected auto, off or HxW (e.g. 512x1024)") from None
    if height < ALIGN or width < ALIGN:
        raise ConfigError(f"--tile {text}: tiles must be at least {ALIGN}×{ALIGN} px")
    return int(height), int(width)


@dataclass(frozen=True)
class Tile:
    """One tile: ``core`` (y0, y1, x0, x1), the output pixels it fills; ``crop`` (y0, y1, x0, x1), the
    window of both views the network sees (the core plus its margins, clipped to the image)."""

    core: tuple[int, int, int, int]
    crop: tuple[int, int, int, int]


def _down(value: int, step: int) -> int:
    return value // step * step


def _up(value: int, step: int) -> int:
    return -(-value // step) * step


def tile_grid(height: int, width: int, core: tuple[int, int], left_margin: int, context: int) -> list[Tile]:
    """The tiles covering an H×W image with cores of ``core`` = (h, w) px (the last row/column smaller).

    Args:
        height, width: the image, pixels.
        core: (h, w) of each tile's filled area, pixels.
        left_margin: columns a crop reaches left of its core (``max_disp`` + context), pixels.
        context: rows above and below, and columns right of, the core, pixels.

    Returns:
        Tiles row by row; crops start at multiples of :data:`ALIGN` (their ends are rounded up to it,
        inside the image), so margins are at least as wide as asked.
    """
    core_h, core_w = core
    tiles = []
    for y0 in range(0, height, core_h):
        y1 = min(height, y0 + core_h)
        for x0 in range(0, width, core_w):
            x1 = min(width, x0 + core_w)
            crop = (
                _down(max(0, y0 - context), ALIGN),
                min(height, _up(y1 + context, ALIGN)),
                _down(max(0, x0 - left_margin), ALIGN),
                min(width, _up(x1 + context, ALIGN)),
            )
            tiles.append(Tile((y0, y1, x0, x1), crop))
    return tiles


@dataclass(frozen=True)
class TilePlan:
    """How one H×W pair runs: ``tiles`` (one tile, the whole image, when untiled).

    Attributes:
        height, width: the pair, pixels.
        tiles: the tiles; ``core`` (h, w) of a tile, None when untiled.
        needed: estimated memory of the untiled run (forward pass + full-size arrays), bytes.
        tile_needed: estimated memory of the largest tile's run, bytes (None when untiled).
        available: the machine's available memory, bytes (None: unknown, no guard).
    """

    height: int
    width: int
    tiles: tuple[Tile, ...]
    core: tuple[int, int] | None
    needed: float
    tile_needed: float | None
    available: float | None

    @property
    def tiled(self) -> bool:
        return len(self.tiles) > 1

    def describe(self) -> str:
        """One line: why and how the pair is tiled, e.g. ``"8000×8000 needs ≈ 55.5 GB, 23.5 GB available:
        running 5 tiles of 8000×1600 (+ margins; ≈ 17.8 GB at a time)"`` (sizes W×H)."""
        have = f"{gigabytes(self.available)} available" if self.available is not None else "available memory unknown"
        if not self.tiled:
            return f"{self.width}×{self.height} needs ≈ {gigabytes(self.needed)}, {have}: one pass"
        h, w = self.core
        return (f"{self.width}×{self.height} needs ≈ {gigabytes(self.needed)}, {have}: running {len(self.tiles)} tiles"
                f" of {w}×{h} (+ margins; ≈ {gigabytes(self.tile_needed)} at a time)")  # fmt: skip


def _tile_cost(height: int, width: int, core: tuple[int, int], left_margin: int, context: int, multiplier: float,
               band_radius: int = 0) -> float:  # fmt: skip
    """Memory of the largest crop of a grid (an interior tile: every margin inside the image), bytes."""
    crop_h = min(height, core[0] + 2 * context + 2 * ALIGN)
    crop_w = min(width, core[1] + left_margin + context + 2 * ALIGN)
    return forward_bytes(crop_h, crop_w, multiplier, band_radius=band_radius)


def _downscale_hint(height: int, width: int, multiplier: float, budget: float, band_radius: int = 0) -> str:
    factor = 2
    while factor < 64 and (forward_bytes(height // factor, width // factor, multiplier, band_radius=band_radius)
                           + full_size_bytes(height // factor, width // factor)) > budget:  # fmt: skip
        factor += 1
    return (f"downscale both views by {factor} (to {width // factor}×{height // factor}) and multiply the"
            f" disparity by {factor}")  # fmt: skip


def plan_tiles(height: int, width: int, mode: str | tuple[int, int], width_multiplier: float, max_disp: int,
               available: float | None, context: int = CONTEXT_PX, band_radius: int = 0) -> TilePlan:  # fmt: skip
    """How to run an H×W pair within ``available`` bytes.

    Args:
        height, width: the pair, pixels.
        mode: "auto" (tile when the untiled run needs more than :data:`~ninet.predict.memory.HEADROOM`
            of ``available``; the fewest tiles that fit), "off" (never), or (h, w) tile cores.
        width_multiplier: the model's channel multiplier (:mod:`ninet.predict.memory`).
        max_disp: the model's disparity range, pixels: how far left of its core a crop reaches (+ context).
        available: bytes the run may use; None: unknown, so no guard and no automatic tiling.
        context: margin around every core, pixels.
        band_radius: the model's ``band_sgm_radius`` (its band match's memory, :mod:`ninet.predict.memory`).

    Raises:
        DataError: one line naming the size, the estimate and the available memory, with how to
            downscale: "off" when the untiled run needs more than is available, a forced tile size
            whose tiles need more, "auto" when even the smallest tiles would not fit.
    """
    mode = parse_tile(mode)
    left_margin = _up(max_disp + context, ALIGN)
    needed = forward_bytes(height, width, width_multiplier, band_radius=band_radius) + full_size_bytes(height, width)
    whole = TilePlan(height, width, (Tile((0, height, 0, width), (0, height, 0, width)),), None, needed, None, available)
    size = f"{width}×{height}"
    have = gigabytes(available) if available is not None else "?"
    if mode == "off" or (mode == "auto" and (available is None or needed <= HEADROOM * available)):
        if available is not None and needed > available:
            raise DataError(f"{size}: the pair needs ≈ {gigabytes(needed)} untiled but {have} is available; run it in"
                            f" tiles (ninet infer --tile auto) or {_downscale_hint(height, width, width_multiplier, HEADROOM * available, band_radius)}")  # fmt: skip
        return whole
    around = full_size_bytes(height, width)
    if mode != "auto":
        tiles = tile_grid(height, width, mode, left_margin, context)
        cost = max(forward_bytes(t.crop[1] - t.crop[0], t.crop[3] - t.crop[2], width_multiplier, band_radius=band_radius)
                   for t in tiles) + around  # fmt: skip
        if available is not None and cost > available:
            raise DataError(f"{size}: tiles of {mode[1]}×{mode[0]} need ≈ {gigabytes(cost)} each but {have} is available;"
                            " choose smaller tiles (--tile) or --tile auto")  # fmt: skip
        return TilePlan(height, width, tuple(tiles), mode, needed, cost, available)
    budget = HEADROOM * available - around
    best = None
    for rows in range(1, math.ceil(height / ALIGN) + 1):
        core_h = _up(math.ceil(height / rows), ALIGN)
        for cols in range(1, math.ceil(width / ALIGN) + 1):
            core_w = _up(math.ceil(width / cols), ALIGN)
            count = math.ceil(height / core_h) * math.ceil(width / core_w)
            if count < 2 or (best is not None and count > best[0]):
                continue
            cost = _tile_cost(height, width, (core_h, core_w), left_margin, context, width_multiplier, band_radius)
            if cost <= budget and (best is None or (count, cost) < best[:2]):
                best = (count, cost, (core_h, core_w))
    if best is None:
        smallest = _tile_cost(height, width, (ALIGN, ALIGN), left_margin, context, width_multiplier, band_radius) + around
        raise DataError(f"{size}: the pair needs ≈ {gigabytes(needed)} and even {ALIGN}×{ALIGN} tiles need"
                        f" ≈ {gigabytes(smallest)}, but {have} is available; {_downscale_hint(height, width, width_multiplier, HEADROOM * available, band_radius)}")  # fmt: skip
    _, cost, core = best
    return TilePlan(height, width, tuple(tile_grid(height, width, core, left_margin, context)), core, needed,
                    cost + around, available)  # fmt: skip


def run_tiled(run: Callable[[np.ndarray, np.ndarray], Prediction], left: np.ndarray, right: np.ndarray,
              tiles: tuple[Tile, ...] | list[Tile]) -> Prediction:  # fmt: skip
    """Predict each tile's crop of both views with ``run`` and stitch the cores.

    Args:
        run: a backend's whole-pair prediction, (h, w, 3) pair → :class:`Prediction` at (h, w).
        left, right: (H, W, 3) views, uint8 or float in [0, 1].
        tiles: :func:`tile_grid`'s tiles, covering the image.

    Returns:
        The :class:`Prediction` at (H, W): disparity px, normals and confidence where ``run`` gives them;
        ``seconds`` the sum over the crops run (tiles sharing a crop run it once).
    """
    height, width = left.shape[:2]
    disparity = np.zeros((height, width), np.float32)
    normals = confidence = None
    seconds = 0.0
    cores_of: dict[tuple[int, int, int, int], list[tuple[int, int, int, int]]] = {}
    for tile in tiles:  # tiles whose margins reach the same window (small cores, large context) run once
        cores_of.setdefault(tile.crop, []).append(tile.core)
    for (y0, y1, x0, x1), cores in cores_of.items():
        part = run(left[y0:y1, x0:x1], right[y0:y1, x0:x1])
        seconds += part.seconds
        for cy0, cy1, cx0, cx1 in cores:
            inner = (slice(cy0 - y0, cy1 - y0), slice(cx0 - x0, cx1 - x0))
            disparity[cy0:cy1, cx0:cx1] = part.disparity[inner]
            if part.normals is not None:
                normals = np.zeros((height, width, 3), np.float32) if normals is None else normals
                normals[cy0:cy1, cx0:cx1] = part.normals[inner]
            if part.confidence is not None:
                confidence = np.zeros((height, width), np.float32) if confidence is None else confidence
                confidence[cy0:cy1, cx0:cx1] = part.confidence[inner]
    return Prediction(disparity, normals, confidence, seconds)
