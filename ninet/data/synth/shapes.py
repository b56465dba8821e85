"""Surfaces of a synthetic scene: analytic shapes in left-view pixels and the disparity plane over each."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ninet.data.synth.textures import Texture


# contains(x, y): x is (h, w) or (1, w), y is (h, 1), float32; returns a bool (h, w) mask.
# bounds(): (x0, y0, x1, y1), the closed bounding box.


@dataclass(frozen=True)
class Polygon:
    """A simple polygon (even–odd rule); ``vertices`` is ((x, y), …) in left-view pixels."""

    vertices: tuple[tuple[float, float], ...]

    def bounds(self) -> tuple[float, float, float, float]:
        v = np.asarray(self.vertices, dtype=np.float64)
        return float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max())

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = np.zeros(np.broadcast_shapes(x.shape, y.shape), dtype=bool)
        v = self.vertices
        for (x1, y1), (x2, y2) in zip(v, v[1:] + v[:1]):
            if y1 == y2:
                continue
            crosses = (y1 > y) != (y2 > y)  # (h, 1): this edge spans the row
            x_cross = x1 + (y - y1) * np.float32((x2 - x1) / (y2 - y1))
            inside ^= crosses & (x < x_cross)
        return inside


@dataclass(frozen=True)
class Ellipse:
    """An ellipse centred at (cx, cy) with semi-axes rx, ry, rotated by ``angle`` (radians); a ring
    when ``inner`` > 0 (the hole is the same ellipse scaled by ``inner`` < 1)."""

    cx: float
    cy: float
    rx: float
    ry: float
    angle: float = 0.0
    inner: float = 0.0

    def bounds(self) -> tuple[float, float, float, float]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        ex, ey = math.hypot(self.rx * c, self.ry * s), math.hypot(self.rx * s, self.ry * c)
        return self.cx - ex, self.cy - ey, self.cx + ex, self.cy + ey

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = x - np.float32(self.cx), y - np.float32(self.cy)
        u = dx * np.float32(c / self.rx) + dy * np.float32(s / self.rx)
        v = dy * np.float32(c / self.ry) - dx * np.float32(s / self.ry)
        r2 = u * u + v * v
        inside = r2 <= 1.0
        return inside & (r2 >= self.inner**2) if self.inner > 0 else inside


@dataclass(frozen=True)
class Strip:
    """A rectangle centred at (cx, cy), ``length`` along direction ``angle`` (radians), ``width`` across."""

    cx: float
    cy: float
    length: float
    width: float
    angle: float = 0.0

    def corners(self) -> list[tuple[float, float]]:
        c, s, hl, hw = math.cos(self.angle), math.sin(self.angle), self.length / 2, self.width / 2
        signs = ((-1, -1), (1, -1), (1, 1), (-1, 1))
        return [(self.cx + i * hl * c - j * hw * s, self.cy + i * hl * s + j * hw * c) for i, j in signs]

    def bounds(self) -> tuple[float, float, float, float]:
        return Polygon(tuple(self.corners())).bounds()

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        dx, dy = x - np.float32(self.cx), y - np.float32(self.cy)
        along = dx * np.float32(c) + dy * np.float32(s)
        across = dy * np.float32(c) - dx * np.float32(s)
        return (np.abs(along) <= self.length / 2) & (np.abs(across) <= self.width / 2)


Shape = Polygon | Ellipse | Strip


@dataclass(frozen=True, eq=False)
class Plane:
    """A textured surface: disparity d = a·x + b·y + c over ``shape``, all in the left view.

    Attributes:
        a, b, c: the left-view disparity plane (a, b in px per px, c in px); a < 1.
        shape: where the surface is, in left-view pixels; None covers everything (the background).
        texture: attached to the surface; None draws a procedural one in :func:`render_planes`.
    """

    a: float
    b: float
    c: float
    shape: Shape | None = None
    texture: Texture | None = field(default=None, repr=False)

    def normal(self) -> np.ndarray:
        """(3,) float64, the unit disparity-space normal (−a, −b, 1)/‖·‖."""
        n = np.array([-self.a, -self.b, 1.0])
        return n / np.linalg.norm(n)


def surface_x(plane: Plane, view: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Left-view x of the surface point seen at view pixels (xs, ys)."""
    if view == "left":
        return xs
    return (xs + (np.float32(plane.b) * ys + np.float32(plane.c))) * np.float32(1.0 / (1.0 - plane.a))


def texture_domain(plane: Plane, height: int, width: int, margin: int = 2) -> tuple[int, int, int, int]:
    """Left-view box (x0, y0, x1, y1), half-open, of the surface points either view can show."""
    xr_hi = max(surface_x(plane, "right", np.float32(width - 1), np.float32(y)) for y in (0, height - 1))
    bx0, by0, bx1, by1 = plane.shape.bounds() if plane.shape is not None else (0, 0, math.inf, height - 1)
    x0, x1 = max(bx0, 0.0), min(bx1, max(width - 1.0, float(xr_hi)))
    y0, y1 = max(by0, 0.0), min(by1, height - 1.0)
    x1, y1 = math.ceil(max(x1, x0)) + margin + 1, math.ceil(max(y1, y0)) + margin + 1
    return math.floor(x0) - margin, math.floor(y0) - margin, x1, y1
