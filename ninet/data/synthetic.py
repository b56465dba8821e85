"""Synthetic stereo scenes: the project's embedded default training data.

A scene is a slanted background plane plus randomly placed, randomly slanted planar objects
(polygons, discs/ellipses, rings, strips; some thin, 1–4 px wide). Each surface is a plane in the
LEFT view with disparity d = a·x + b·y + c over an analytic shape in left-view coordinates, with a
texture attached to it (:class:`~ninet.data.textures.Texture`).

Right view. A left pixel x_l matches x_r = x_l − d(x_l, y), so x_r = (1 − a)·x_l − b·y − c and,
for 1 − a > 0, the surface point seen at right pixel x_r is

    x_l(x_r, y) = (x_r + b·y + c) / (1 − a),        d_r(x_r, y) = x_l − x_r = (a·x_r + b·y + c) / (1 − a).

Both views are rendered *exactly*: at every pixel each surface is tested with its analytic shape
at the surface point x_l (x_l = x in the left view, x_l(x_r, y) in the right), the visible one is
the largest disparity (a disparity z-buffer per view), and its texture is sampled (``cv2.remap``,
bilinear) at that surface point. Nothing is forward-warped, so left(x, y) = right(x − d, y) up to
the camera effects (per-view gain/bias/gamma, noise, blur) and the sampling of the right image.

Occlusion is exact too: a left pixel is occluded when x − d < 0 or when another surface covers
the right-view point (x − d, y) with a larger disparity.
"""

from __future__ import annotations

import functools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ninet.data.textures import Texture, load_photos, photo_texture, procedural_texture
from ninet.errors import ConfigError

__all__ = [
    "SynthConfig", "Polygon", "Ellipse", "Strip", "Plane", "Texture",
    "render_scene", "render_planes", "sample_planes", "load_photos",
]  # fmt: skip


@dataclass(frozen=True)
class SynthConfig:
    """Scene generator settings. Lengths in pixels, disparities in pixels at ``height``×``width``.

    Attributes:
        height, width: image size.
        max_disp: every disparity (both views) lies in [0, max_disp].
        objects: (min, max) number of objects, inclusive.
        thin_fraction: share of thin objects (strips and rings ``thin_width`` wide).
        thin_width: (min, max) width of thin objects.
        object_size: (min, max) object radius, log-uniform.
        max_slope: bound on |a| and |b| of object planes (disparity px per px); < 0.8, so 1 − a > 0.2.
        foreground_prob: chance of one large object near ``max_disp``.
        background_disp: (min, max) of the background's smallest disparity.
        background_slope: max |a| and max |b| of the background plane.
        photo_fraction: share of surfaces textured by photos, when photos are given.
        textures: a folder of photos (read once per process), or None for procedural only.
        photo_zoom: (min, max) view pixels per photo pixel.
        low_texture_prob, repetitive_prob: shares of nearly uniform and of repetitive procedural textures.
        ambient: (min, max) ambient share of the Lambertian shading of each surface.
        gain_jitter: per-view, per-channel relative gain difference (0 disables).
        bias_jitter: per-view, per-channel offset, grey levels (0 disables).
        gamma_jitter: per-view, per-channel gamma − 1 (0 disables).
        noise_std: (min, max) std of the Gaussian pixel noise, grey levels; (0, 0) disables.
        blur_prob: chance of a slight Gaussian blur of both views (sigma jittered per view).
        blur_sigma: (min, max) blur sigma, pixels.
    """

    height: int = 320
    width: int = 640
    max_disp: float = 192.0
    objects: tuple[int, int] = (4, 14)
    thin_fraction: float = 0.2
    thin_width: tuple[float, float] = (1.0, 4.0)
    object_size: tuple[float, float] = (12.0, 150.0)
    max_slope: float = 0.5
    foreground_prob: float = 0.6
    background_disp: tuple[float, float] = (0.0, 24.0)
    background_slope: tuple[float, float] = (0.04, 0.15)
    photo_fraction: float = 0.6
    textures: str | None = None
    photo_zoom: tuple[float, float] = (0.5, 2.0)
    low_texture_prob: float = 0.12
    repetitive_prob: float = 0.2
    ambient: tuple[float, float] = (0.45, 0.85)
    gain_jitter: float = 0.05
    bias_jitter: float = 4.0
    gamma_jitter: float = 0.05
    noise_std: tuple[float, float] = (0.0, 3.0)
    blur_prob: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 0.8)

    def __post_init__(self):
        if self.height < 8 or self.width < 8:
            raise ConfigError(f"SynthConfig: image size must be at least 8×8, got {self.height}×{self.width}")
        if not 0 <= self.max_slope < 0.8:
            raise ConfigError(f"SynthConfig.max_slope must be in [0, 0.8) so that 1 − a > 0.2, got {self.max_slope}")
        for name in ("objects", "thin_width", "object_size", "background_disp", "photo_zoom", "ambient", "noise_std", "blur_sigma"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise ConfigError(f"SynthConfig.{name} must be a range (min ≤ max, min ≥ 0), got {(lo, hi)}")
        if self.background_disp[1] >= self.max_disp / 2:
            raise ConfigError(f"SynthConfig.background_disp must stay below max_disp / 2, got {self.background_disp}")


# ---------------------------------------------------------------- shapes (left-view coordinates)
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
        return [(self.cx + i * hl * c - j * hw * s, self.cy + i * hl * s + j * hw * c) for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))]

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


# ---------------------------------------------------------------- rendering


def _rows_cols(plane: Plane, view: str, h: int, w: int) -> tuple[int, int, int, int] | None:
    """Pixel box (y0, y1, x0, x1), half-open, that can show ``plane`` in ``view``."""
    if plane.shape is None:
        return 0, h, 0, w
    bx0, by0, bx1, by1 = plane.shape.bounds()
    y0, y1 = max(0, math.ceil(by0)), min(h, math.floor(by1) + 1)
    if view == "left":
        x0, x1 = math.ceil(bx0), math.floor(bx1) + 1
    else:  # x_r = (1 − a)·x_l − b·y − c is linear: its extremes are at the corners
        xr = [(1 - plane.a) * x - plane.b * y - plane.c for x in (bx0, bx1) for y in (y0, y1 - 1)]
        x0, x1 = math.ceil(min(xr)), math.floor(max(xr)) + 1
    x0, x1 = max(0, x0), min(w, x1)
    return (y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


def _surface_x(plane: Plane, view: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Left-view x of the surface point seen at view pixels (xs, ys)."""
    if view == "left":
        return xs
    return (xs + (np.float32(plane.b) * ys + np.float32(plane.c))) * np.float32(1.0 / (1.0 - plane.a))


def _zbuffer(planes: Sequence[Plane], view: str, h: int, w: int):
    """Disparity, plane id and, per plane, (box, surface x) of one view."""
    disparity = np.full((h, w), -np.inf, np.float32)
    ids = np.full((h, w), -1, np.int32)
    cache: list = [None] * len(planes)
    for i, p in enumerate(planes):
        box = _rows_cols(p, view, h, w)
        if box is None:
            continue
        y0, y1, x0, x1 = box
        ys = np.arange(y0, y1, dtype=np.float32)[:, None]
        xl = _surface_x(p, view, np.arange(x0, x1, dtype=np.float32)[None, :], ys)
        d = np.broadcast_to(xl * np.float32(p.a) + (ys * np.float32(p.b) + np.float32(p.c)), (y1 - y0, x1 - x0))
        sub = disparity[y0:y1, x0:x1]
        closer = d > sub
        if p.shape is not None:
            closer &= p.shape.contains(xl, ys)
        np.copyto(sub, d, where=closer)
        np.copyto(ids[y0:y1, x0:x1], i, where=closer)
        cache[i] = (box, xl)
    return disparity, ids, cache


def _shade(planes: Sequence[Plane], textures: Sequence[Texture], ids: np.ndarray, cache) -> np.ndarray:
    """Sample each visible surface's texture at its surface points: (h, w, 3) uint8."""
    image = np.zeros((*ids.shape, 3), np.uint8)
    for i, (tex, entry) in enumerate(zip(textures, cache)):
        if entry is None:
            continue
        (y0, y1, x0, x1), xl = entry
        mine = ids[y0:y1, x0:x1] == i
        rows, cols = np.flatnonzero(mine.any(axis=1)), np.flatnonzero(mine.any(axis=0))
        if rows.size == 0:
            continue
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        xs = xl[r0:r1, c0:c1] if xl.shape[0] > 1 else xl[:, c0:c1]
        ys = np.arange(y0 + r0, y0 + r1, dtype=np.float32)[:, None]
        (m00, m01, m02), (m10, m11, m12) = tex.affine.astype(np.float32)
        map_x = np.broadcast_to(xs * m00 + (ys * m01 + m02), (r1 - r0, c1 - c0)).astype(np.float32)
        map_y = np.broadcast_to(xs * m10 + (ys * m11 + m12), (r1 - r0, c1 - c0)).astype(np.float32)
        sampled = cv2.remap(tex.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
        if tex.colour is not None:
            sampled = cv2.transform(sampled, tex.colour)
        np.copyto(image[y0 + r0 : y0 + r1, x0 + c0 : x0 + c1], sampled, where=mine[r0:r1, c0:c1, None])
    return image


def _occluded(planes: Sequence[Plane], disparity: np.ndarray, view: str, eps: float = 2e-3) -> np.ndarray:
    """Pixels of ``view`` whose surface point is hidden (or out of the image) in the other view."""
    h, w = disparity.shape
    other = "right" if view == "left" else "left"
    sign = -1.0 if view == "left" else 1.0  # left pixel x shows at x − d on the right, right x_r at x_r + d
    xq = np.arange(w, dtype=np.float32)[None, :] + np.float32(sign) * disparity
    occluded = (xq < 0) | (xq > w - 1)
    d_max = float(disparity.max())
    for p in planes:
        box = _rows_cols(p, other, h, w)
        if box is None:
            continue
        y0, y1, x0, x1 = box  # pixels whose query point may fall in [x0, x1)
        x0, x1 = (x0, min(w, math.ceil(x1 + d_max) + 1)) if view == "left" else (max(0, math.floor(x0 - d_max) - 1), x1)
        ys = np.arange(y0, y1, dtype=np.float32)[:, None]
        xl = _surface_x(p, other, xq[y0:y1, x0:x1], ys)
        d = xl * np.float32(p.a) + (ys * np.float32(p.b) + np.float32(p.c))
        hides = d > disparity[y0:y1, x0:x1] + np.float32(eps)
        if p.shape is not None:
            hides &= p.shape.contains(xl, ys)
        occluded[y0:y1, x0:x1] |= hides
    return occluded


def texture_domain(plane: Plane, height: int, width: int, margin: int = 2) -> tuple[int, int, int, int]:
    """Left-view box (x0, y0, x1, y1), half-open, of the surface points either view can show."""
    xr_hi = max(_surface_x(plane, "right", np.float32(width - 1), np.float32(y)) for y in (0, height - 1))
    bx0, by0, bx1, by1 = plane.shape.bounds() if plane.shape is not None else (0, 0, math.inf, height - 1)
    x0, x1 = max(bx0, 0.0), min(bx1, max(width - 1.0, float(xr_hi)))
    y0, y1 = max(by0, 0.0), min(by1, height - 1.0)
    return math.floor(x0) - margin, math.floor(y0) - margin, math.ceil(max(x1, x0)) + margin + 1, math.ceil(max(y1, y0)) + margin + 1


def _camera(image: np.ndarray, rng: np.random.Generator, config: SynthConfig, blur: float, noise: float) -> np.ndarray:
    """Per-view photometric response (gain, bias, gamma per channel), blur and Gaussian noise."""
    if config.gain_jitter or config.bias_jitter or config.gamma_jitter:
        v = np.linspace(0.0, 1.0, 256)[:, None]
        gain = 1 + rng.uniform(-config.gain_jitter, config.gain_jitter, 3)
        gamma = 1 + rng.uniform(-config.gamma_jitter, config.gamma_jitter, 3)
        bias = rng.uniform(-config.bias_jitter, config.bias_jitter, 3)
        lut = 255.0 * gain * v**gamma + bias
        image = cv2.LUT(image, np.clip(lut + 0.5, 0, 255).astype(np.uint8).reshape(1, 256, 3))
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur * rng.uniform(0.9, 1.1))
    if noise > 0:  # 256 Gaussian quantiles, indexed by uniform bytes: exact quantiles, fast
        q = np.array([statistics.NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
        dither = (np.arange(256) * 0.6180339887) % 1.0 - 0.5
        lut = np.round(noise * q + dither).astype(np.int16).reshape(1, 256, 1)
        image = cv2.add(image, cv2.LUT(rng.integers(0, 256, image.shape, dtype=np.uint8), lut), dtype=cv2.CV_8U)
    return image


def render_planes(
    planes: Sequence[Plane], config: SynthConfig = SynthConfig(), rng: np.random.Generator | None = None
) -> dict[str, np.ndarray]:
    """Render a stereo pair of textured disparity planes exactly, in both views.

    Args:
        planes: the surfaces; ``planes[0]`` must have ``shape=None`` (the background, covering
            every pixel of both views). A plane without a texture gets a procedural one.
        config: image size and the camera effects (gain/bias/gamma jitter, noise, blur).
        rng: draws the missing textures and the camera effects; None is ``default_rng(0)``.

    Returns:
        ``left``, ``right``: (H, W, 3) uint8 RGB.
        ``disparity``: (H, W) float32, left-view disparity in pixels: left(x, y) ≈ right(x − d, y).
        ``disparity_right``: (H, W) float32, right-view disparity: right(x, y) ≈ left(x + d, y).
        ``normals``: (H, W, 3) float32, unit disparity-space normal (−a, −b, 1)/‖·‖ of the visible plane.
        ``occlusion``: (H, W) bool, left pixels not visible in the right view (hidden or x − d < 0).
        ``occlusion_right``: (H, W) bool, right pixels not visible in the left view.
        ``plane_id``, ``plane_id_right``: (H, W) int32, index into ``planes`` of the visible plane.

    Raises:
        ConfigError: when ``planes[0]`` is not a background or a plane has a ≥ 1.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    h, w = config.height, config.width
    if not planes or planes[0].shape is not None:
        raise ConfigError("render_planes: planes[0] must be the background (shape=None)")
    for i, p in enumerate(planes):
        if not p.a < 1:
            raise ConfigError(f"render_planes: plane {i} has a = {p.a} ≥ 1, it would not be visible in the right view")
    textures = []
    for p in planes:
        if p.texture is None:
            x0, y0, x1, y1 = texture_domain(p, h, w)
            textures.append(Texture.at(procedural_texture(rng, y1 - y0, x1 - x0), x0, y0))
        else:
            textures.append(p.texture)

    out: dict[str, np.ndarray] = {}
    for view in ("left", "right"):
        disparity, ids, cache = _zbuffer(planes, view, h, w)
        key = "" if view == "left" else "_right"
        out[view] = _shade(planes, textures, ids, cache)
        out["disparity" + key] = disparity
        out["plane_id" + key] = ids
    table = np.stack([p.normal() for p in planes]).astype(np.float32)
    out["normals"] = table[out["plane_id"]]
    out["occlusion"] = _occluded(planes, out["disparity"], "left")
    out["occlusion_right"] = _occluded(planes, out["disparity_right"], "right")

    blur = rng.uniform(*config.blur_sigma) if rng.random() < config.blur_prob else 0.0
    noise = rng.uniform(*config.noise_std)
    out["left"] = _camera(out["left"], rng, config, blur, noise)
    out["right"] = _camera(out["right"], rng, config, blur, noise)
    return out


# ---------------------------------------------------------------- random scenes


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _random_shape(rng: np.random.Generator, cx: float, cy: float, size: float, thin: bool, config: SynthConfig) -> Shape:
    angle = rng.uniform(0, math.pi)
    if thin:
        width = rng.uniform(*config.thin_width)
        if rng.random() < 0.6:
            return Strip(cx, cy, _log_uniform(rng, 30.0, 2.0 * config.width / 3), width, angle)
        rx = max(size, 8.0)
        ry = rx * rng.uniform(0.5, 1.0)
        return Ellipse(cx, cy, rx, ry, angle, inner=1.0 - width / ry)
    u = rng.random()
    if u < 0.45:  # star-shaped polygon
        k = int(rng.integers(3, 9))
        theta = np.sort(rng.uniform(0, 2 * math.pi, k))
        r = size * rng.uniform(0.4, 1.0, k)
        return Polygon(tuple((cx + ri * math.cos(t), cy + ri * math.sin(t)) for ri, t in zip(r, theta)))
    if u < 0.75:
        return Ellipse(cx, cy, size, size * rng.uniform(0.3, 1.0), angle)
    if u < 0.85:
        return Ellipse(cx, cy, size, size * rng.uniform(0.5, 1.0), angle, inner=rng.uniform(0.3, 0.8))
    return Strip(cx, cy, 2 * size, size * rng.uniform(0.1, 0.6), angle)


def _texture(rng, config, plane: Plane, photos, brightness: float) -> Texture:
    h, w = config.height, config.width
    x0, y0, x1, y1 = texture_domain(plane, h, w)
    if photos and rng.random() < config.photo_fraction:
        photo = photos[int(rng.integers(len(photos)))]
        return photo_texture(rng, photo, ((x0 + x1) / 2, (y0 + y1) / 2), config.photo_zoom, brightness)
    kw = dict(brightness=brightness, low_texture_prob=config.low_texture_prob, repetitive_prob=config.repetitive_prob)
    if isinstance(plane.shape, Strip):  # texture in the strip's own frame: length × width, not its bounding box
        s = plane.shape
        c, si = math.cos(s.angle), math.sin(s.angle)
        tw, th = math.ceil(s.length) + 4, math.ceil(s.width) + 4
        affine = np.array([[c, si, -(c * s.cx + si * s.cy) + tw / 2], [-si, c, (si * s.cx - c * s.cy) + th / 2]])
        return Texture(procedural_texture(rng, th, tw, **kw), affine)
    return Texture.at(procedural_texture(rng, y1 - y0, x1 - x0, **kw), x0, y0)


def sample_planes(rng: np.random.Generator, config: SynthConfig = SynthConfig(), photos: Sequence[np.ndarray] | None = None) -> list[Plane]:
    """Draw a random scene: a background plane, then objects in front of it.

    Every disparity the planes show in either view lies in [0, max_disp]; objects lie in front
    of the background; one object in ``foreground_prob`` of the scenes is large and near
    ``max_disp``. Textures are drawn here (photos with ``photo_fraction`` when given), with a
    Lambertian shading from one random light.

    Args:
        rng: the random generator.
        config: the scene settings.
        photos: (h, w, 3) uint8 RGB images for photo textures, or None.

    Returns:
        The planes, background first.
    """
    h, w, dmax = config.height, config.width, config.max_disp
    light = rng.normal(size=3)
    light[2] = abs(light[2]) + 1.0
    light /= np.linalg.norm(light)
    ambient = rng.uniform(*config.ambient)

    def shading(p: Plane) -> float:
        return ambient + (1 - ambient) * max(0.0, float(p.normal() @ light))

    corners = [(x, y) for x in (0, w - 1) for y in (0, h - 1)]
    a = rng.uniform(-1, 1) * config.background_slope[0]
    b = rng.uniform(-0.3, 1) * config.background_slope[1]
    lin = [a * x + b * y for x, y in corners]
    c = rng.uniform(*config.background_disp) * max(1.0, 1 - a) - min(lin)  # ≥ the drawn minimum in both views
    background = Plane(a, b, c)
    planes = [Plane(a, b, c, None, _texture(rng, config, background, photos, shading(background)))]

    n = int(rng.integers(config.objects[0], config.objects[1] + 1))
    foreground = n - 1 if rng.random() < config.foreground_prob else -1
    for k in range(n):
        thin = rng.random() < config.thin_fraction
        size = _log_uniform(rng, *config.object_size)
        if k == foreground:
            thin, size = False, rng.uniform(0.25, 0.5) * min(h, w)
        shape = _random_shape(rng, rng.uniform(-0.05, 1.05) * w, rng.uniform(-0.05, 1.05) * h, size, thin, config)
        bx0, by0, bx1, by1 = shape.bounds()  # the part either view may show
        bx0, bx1, by0, by1 = max(bx0, 0.0), min(bx1, w - 1 + dmax), max(by0, 0.0), min(by1, h - 1.0)
        if bx0 > bx1 or by0 > by1:
            continue
        box = [(x, y) for x in (bx0, bx1) for y in (by0, by1)]
        floor = max(background.a * x + background.b * y + background.c for x, y in box) + 1.0
        ceil = dmax - 1.0
        if floor > ceil - 2.0:
            continue
        a, b = (0.0, 0.0) if rng.random() < 0.2 else tuple(rng.uniform(-1, 1, 2) * config.max_slope)
        half = abs(a) * (bx1 - bx0) / 2 + abs(b) * (by1 - by0) / 2
        allowed = 0.45 * (ceil - floor)
        if half > allowed:
            a, b, half = a * allowed / half, b * allowed / half, allowed
        u = rng.uniform(0.85, 1.0) if k == foreground else rng.random() ** 1.3
        mid = floor + half + u * (ceil - floor - 2 * half)
        c = mid - a * (bx0 + bx1) / 2 - b * (by0 + by1) / 2
        plane = Plane(float(a), float(b), float(c), shape)
        planes.append(Plane(plane.a, plane.b, plane.c, shape, _texture(rng, config, plane, photos, shading(plane))))
    return planes


@functools.lru_cache(maxsize=2)
def _cached_photos(folder: str, max_side: int) -> tuple[np.ndarray, ...]:
    photos = tuple(load_photos(folder, max_side))
    for p in photos:
        p.setflags(write=False)
    return photos


def render_scene(seed: int, config: SynthConfig = SynthConfig(), photos: list[np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """One random synthetic stereo scene, deterministic per ``seed``.

    Args:
        seed: seeds ``np.random.default_rng``; no global random state is used.
        config: the scene settings.
        photos: (h, w, 3) uint8 RGB images for photo textures (see :func:`load_photos`); None uses
            ``config.textures`` (read once per process and cached) or, without it, procedural only.

    Returns:
        The dict of :func:`render_planes`: ``left``, ``right`` (H, W, 3) uint8; ``disparity``,
        ``disparity_right`` (H, W) float32 pixels in [0, max_disp]; ``normals`` (H, W, 3)
        float32; ``occlusion``, ``occlusion_right`` (H, W) bool; ``plane_id``,
        ``plane_id_right`` (H, W) int32.
    """
    rng = np.random.default_rng(seed)
    if photos is None and config.textures:
        photos = list(_cached_photos(str(Path(config.textures).resolve()), 512))
    return render_planes(sample_planes(rng, config, photos), config, rng)
