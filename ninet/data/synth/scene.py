"""Synthetic stereo scenes: the project's embedded default training data.

A scene is a slanted background plane plus randomly placed, randomly slanted planar objects
(polygons, discs/ellipses, rings, strips; some thin, 1–4 px wide). Each surface is a plane in the
LEFT view with disparity d = a·x + b·y + c over an analytic shape in left-view coordinates, with a
texture attached to it (:class:`~ninet.data.synth.textures.Texture`).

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
from pathlib import Path

import cv2
import numpy as np

from ninet.data.synth.sampling import sample_planes
from ninet.data.synth.shapes import Ellipse, Plane, Polygon, Strip, surface_x, texture_domain
from ninet.data.synth.config import SynthConfig
from ninet.data.synth.textures import Texture, load_photos, procedural_texture
from ninet.errors import ConfigError

__all__ = [
    "SynthConfig", "Polygon", "Ellipse", "Strip", "Plane", "Texture",
    "render_scene", "render_planes", "sample_planes", "load_photos", "texture_domain",
]  # fmt: skip


# ---------------------------------------------------------------- rendering


def _rows_cols(plane: Plane, view: str, h: int, w: int, pad: int = 0) -> tuple[int, int, int, int] | None:
    """Pixel box (y0, y1, x0, x1), half-open, that can show ``plane`` in ``view``, widened by ``pad`` columns."""
    if plane.shape is None:
        return 0, h, 0, w
    bx0, by0, bx1, by1 = plane.shape.bounds()
    y0, y1 = max(0, math.ceil(by0)), min(h, math.floor(by1) + 1)
    if view == "left":
        x0, x1 = math.ceil(bx0), math.floor(bx1) + 1
    else:  # x_r = (1 − a)·x_l − b·y − c is linear: its extremes are at the corners
        xr = [(1 - plane.a) * x - plane.b * y - plane.c for x in (bx0, bx1) for y in (y0, y1 - 1)]
        x0, x1 = math.ceil(min(xr)), math.floor(max(xr)) + 1
    x0, x1 = max(0, x0 - pad), min(w, x1 + pad)
    return (y0, y1, x0, x1) if y0 < y1 and x0 < x1 else None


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
        xl = surface_x(p, view, np.arange(x0, x1, dtype=np.float32)[None, :], ys)
        d = np.broadcast_to(xl * np.float32(p.a) + (ys * np.float32(p.b) + np.float32(p.c)), (y1 - y0, x1 - x0))
        sub = disparity[y0:y1, x0:x1]
        closer = d > sub
        if p.shape is not None:
            closer &= p.shape.contains(xl, ys)
        np.copyto(sub, d, where=closer)
        np.copyto(ids[y0:y1, x0:x1], i, where=closer)
        cache[i] = (box, xl)
    return disparity, ids, cache


def _sample(tex: Texture, xs: np.ndarray, ys: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Texture colours at surface points (xs (h, w) or (1, w), ys (h, 1)): (h, w, 3) uint8."""
    (m00, m01, m02), (m10, m11, m12) = tex.affine
    x0, y0 = m00 * float(xs[0, 0]) + m01 * float(ys[0, 0]) + m02, m10 * float(xs[0, 0]) + m11 * float(ys[0, 0]) + m12
    h, w = shape
    if (
        xs.shape[0] == 1 and (m00, m01, m10, m11) == (1, 0, 0, 1) and float(x0).is_integer()
        and float(y0).is_integer() and 0 <= x0 <= tex.image.shape[1] - w and 0 <= y0 <= tex.image.shape[0] - h
    ):  # a translation by whole pixels of a left-view grid: the texture's own pixels, no interpolation
        sampled = tex.image[int(y0) : int(y0) + h, int(x0) : int(x0) + w]
    else:
        f = np.float32
        map_x = np.broadcast_to(xs * f(m00) + (ys * f(m01) + f(m02)), shape)
        map_y = np.broadcast_to(xs * f(m10) + (ys * f(m11) + f(m12)), shape)
        sampled = cv2.remap(tex.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    return sampled if tex.colour is None else cv2.transform(sampled, tex.colour)


def _shade(textures: Sequence[Texture], ids: np.ndarray, cache) -> np.ndarray:
    """Sample each visible surface's texture at its surface points: (h, w, 3) uint8."""
    image = None
    for i, (tex, entry) in enumerate(zip(textures, cache)):
        if entry is None:
            continue
        (y0, y1, x0, x1), xl = entry
        ys = np.arange(y0, y1, dtype=np.float32)[:, None]
        if i == 0:  # the background covers the whole view: draw it everywhere, the objects go on top
            image = np.array(_sample(tex, xl, ys, ids.shape))
            continue
        mine = ids[y0:y1, x0:x1] == i
        rows, cols = np.flatnonzero(mine.any(axis=1)), np.flatnonzero(mine.any(axis=0))
        if rows.size == 0:
            continue
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        xs = xl[r0:r1, c0:c1] if xl.shape[0] > 1 else xl[:, c0:c1]
        sampled = _sample(tex, xs, ys[r0:r1], (r1 - r0, c1 - c0))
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
        box = _rows_cols(p, other, h, w, pad=1)  # queries are sub-pixel: a shape between pixel centres counts
        if box is None:
            continue
        y0, y1, x0, x1 = box  # the pixels whose query point may fall in [x0, x1)
        if view == "left":
            x1 = min(w, math.ceil(x1 + d_max) + 1)
        else:
            x0 = max(0, math.floor(x0 - d_max) - 1)
        ys = np.arange(y0, y1, dtype=np.float32)[:, None]
        xl = surface_x(p, other, xq[y0:y1, x0:x1], ys)
        d = xl * np.float32(p.a) + (ys * np.float32(p.b) + np.float32(p.c))
        hides = d > disparity[y0:y1, x0:x1] + np.float32(eps)
        if p.shape is not None:
            hides &= p.shape.contains(xl, ys)
        occluded[y0:y1, x0:x1] |= hides
    return occluded


#: the 256 quantiles (k + ½)/256 of N(0, 1), and a fixed sub-integer dither that keeps rounded noise unbiased
_GAUSS_QUANTILES = np.array([statistics.NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
_DITHER = (np.arange(256) * 0.6180339887) % 1.0 - 0.5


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
    if noise > 0:  # Gaussian quantiles indexed by uniform random bytes: fast, exact in distribution up to 256 levels
        lut = np.round(noise * _GAUSS_QUANTILES + _DITHER).astype(np.int16).reshape(1, 256, 1)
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
            raise ConfigError(f"render_planes: plane {i} has a = {p.a} ≥ 1: it folds over in the right view")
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
        out[view] = _shade(textures, ids, cache)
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


@functools.lru_cache(maxsize=2)
def _cached_photos(folder: str, max_side: int) -> tuple[np.ndarray, ...]:
    photos = tuple(load_photos(folder, max_side))
    for p in photos:
        p.setflags(write=False)
    return photos


def render_scene(
    seed: int, config: SynthConfig = SynthConfig(), photos: list[np.ndarray] | None = None
) -> dict[str, np.ndarray]:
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
