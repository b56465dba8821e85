"""Random synthetic scenes: a slanted background and objects of random shape, slant, size and texture."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ninet.data.synth.shapes import Ellipse, Plane, Polygon, Strip, texture_domain
from ninet.data.synth.config import SynthConfig
from ninet.data.synth.textures import Texture, photo_texture, procedural_texture


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _random_shape(rng: np.random.Generator, cx: float, cy: float, size: float, thin: bool, config: SynthConfig):
    angle = rng.uniform(0, math.pi)
    if thin:
        width = rng.uniform(*config.thin_width)
        if rng.random() < 0.6:
            longest = 2.0 * max(config.width, config.height) / 3
            return Strip(cx, cy, _log_uniform(rng, min(30.0, longest / 2), longest), width, angle)
        r = max(size, 8.0)  # a circular ring: the same width all round
        return Ellipse(cx, cy, r, r, angle, inner=1.0 - width / r)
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
        max_angle = 0.3 if plane.shape is None else math.pi  # a level-ish background photo covers the view
        return photo_texture(rng, photo, (x0, y0, x1, y1), config.photo_zoom, brightness, max_angle)
    kw = dict(brightness=brightness, low_texture_prob=config.low_texture_prob, repetitive_prob=config.repetitive_prob)
    if isinstance(plane.shape, Strip):  # texture in the strip's own frame: length × width, not its bounding box
        s = plane.shape
        c, si = math.cos(s.angle), math.sin(s.angle)
        tw, th = math.ceil(s.length) + 4, math.ceil(s.width) + 4
        affine = np.array([[c, si, -(c * s.cx + si * s.cy) + tw / 2], [-si, c, (si * s.cx - c * s.cy) + th / 2]])
        return Texture(procedural_texture(rng, th, tw, **kw), affine)
    return Texture.at(procedural_texture(rng, y1 - y0, x1 - x0, **kw), x0, y0)


def sample_planes(
    rng: np.random.Generator, config: SynthConfig = SynthConfig(), photos: Sequence[np.ndarray] | None = None
) -> list[Plane]:
    """Draw a random scene: a background plane, then objects in front of it.

    The scene's largest disparity ``s·max_disp`` is drawn first (``s`` log-uniform in
    ``scene_disp``, at least 16 px); every disparity the planes show in either view lies in [0, s·max_disp];
    objects lie in front of the background; one object in ``foreground_prob`` of the scenes is
    large and near ``s·max_disp``. Textures are drawn here (photos with ``photo_fraction`` when given), with a
    Lambertian shading from one random light.

    Args:
        rng: the random generator.
        config: the scene settings.
        photos: (h, w, 3) uint8 RGB images for photo textures, or None.

    Returns:
        The planes, background first.
    """
    h, w = config.height, config.width
    share = _log_uniform(rng, *config.scene_disp) if config.scene_disp[0] < config.scene_disp[1] else config.scene_disp[0]
    dmax = max(config.max_disp * share, min(config.max_disp, 16.0))  # room for a few depth layers
    share = dmax / config.max_disp
    light = rng.normal(size=3)
    light[2] = abs(light[2]) + 1.0
    light /= np.linalg.norm(light)
    ambient = rng.uniform(*config.ambient)

    def shading(p: Plane) -> float:
        return ambient + (1 - ambient) * max(0.0, float(p.normal() @ light))

    corners = [(x, y) for x in (0, w - 1) for y in (0, h - 1)]
    a = rng.uniform(-1, 1) * config.background_slope[0]
    b = rng.uniform(-0.3, 1) * config.background_slope[1]
    lo, hi = (share * v for v in config.background_disp)
    d_min = lo + (hi - lo) * rng.random() ** 2
    while True:  # flatten a background that would reach beyond max_disp / 2 (small max_disp)
        lin = [a * x + b * y for x, y in corners]
        c = d_min * max(1.0, 1 - a) - min(lin)  # ≥ d_min in both views (right: (a·x_r + b·y + c)/(1 − a))
        if max(max(lin) + c, (max(lin) + c) / (1 - a)) <= max(dmax / 2, d_min + 1) or abs(a) + abs(b) < 1e-6:
            break
        a, b = a / 2, b / 2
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
