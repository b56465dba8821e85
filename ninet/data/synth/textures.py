"""Surface textures for the synthetic scenes: procedural patterns and photographs.

A texture is an image plus an affine map from a surface's *left-view* coordinates (x, y) to the
image's pixels, so it is attached to the surface: both views sample it at the same surface point
(:class:`Texture`). Procedural textures (:func:`procedural_texture`) are a scalar pattern in [0, 1]
coloured through a random palette: multi-scale value noise, stripes, checkers, blobs, tiled motifs
(repetitive), gradients and nearly flat fields (low texture), from 2-px grain to whole-image
scales. Photo textures (:func:`photo_texture`) are random crops of real photographs, scaled,
rotated, mirrored and colour-shifted, as FlyingThings3D does.

All randomness comes from the ``np.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ninet.errors import DataError

#: file suffixes :func:`load_photos` tries
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")

#: procedural kinds, grouped: low texture, repetitive, irregular
LOW_TEXTURE_KINDS = ("flat", "gradient")
REPETITIVE_KINDS = ("stripes", "checker", "tiles")
IRREGULAR_KINDS = ("noise", "colour_noise", "blobs")
KINDS = LOW_TEXTURE_KINDS + REPETITIVE_KINDS + IRREGULAR_KINDS


@dataclass(frozen=True, eq=False)
class Texture:
    """An image attached to a surface.

    Attributes:
        image: (h, w, 3) uint8 RGB, sampled bilinearly with mirrored borders.
        affine: (2, 3) float, maps a left-view surface point (x, y, 1) to image pixel (u, v).
        colour: (3, 4) float or None: RGB' = colour[:, :3] @ RGB + colour[:, 3], applied after
            sampling (grey levels; saturating). None leaves the colours as sampled.
    """

    image: np.ndarray
    affine: np.ndarray
    colour: np.ndarray | None = None

    @staticmethod
    def at(image: np.ndarray, x0: float, y0: float) -> Texture:
        """A texture whose pixel (0, 0) lies at left-view point (x0, y0), one image pixel per view pixel."""
        return Texture(image, np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0]]))


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def random_palette(rng: np.random.Generator, contrast: float = 1.0, brightness: float = 1.0) -> np.ndarray:
    """A random colour ramp through 2–4 colours, as a ``cv2.LUT`` table.

    Args:
        rng: the random generator.
        contrast: 0 … 1, how far the colours lie from the first one (0: a single colour).
        brightness: multiplies every colour (lighting).

    Returns:
        (1, 256, 3) uint8.
    """
    k = int(rng.integers(2, 5))
    base = rng.uniform(0.0, 255.0, 3)
    colours = base + contrast * (rng.uniform(0.0, 255.0, (k, 3)) - base)
    colours[0] = base
    if rng.random() < 0.3:  # greyish ramps are common in real scenes
        colours = colours.mean(axis=1, keepdims=True) + 0.3 * (colours - colours.mean(axis=1, keepdims=True))
    stops = np.concatenate(([0.0], np.sort(rng.uniform(0.0, 1.0, k - 2)), [1.0]))
    t = np.linspace(0.0, 1.0, 256)
    lut = np.stack([np.interp(t, stops, colours[:, c]) for c in range(3)], axis=-1) * brightness
    return np.clip(lut + 0.5, 0, 255).astype(np.uint8).reshape(1, 256, 3)


def fractal_noise(
    rng: np.random.Generator, height: int, width: int, finest: float, octaves: int = 5, roughness: float = 0.7
) -> np.ndarray:
    """Multi-scale value noise, synthesised coarse to fine.

    Args:
        rng: the random generator.
        height, width: output size, pixels.
        finest: cell size of the finest octave, pixels (≥ 2 keeps it nearly band-limited).
        octaves: number of octaves; cell sizes finest·2^k, k < octaves.
        roughness: amplitude of an octave ∝ cell^roughness (0: white-ish, 1: smooth).

    Returns:
        (height, width) float32, min–max normalised to [0, 1].
    """
    gh = max(2, math.ceil(height / (finest * 2 ** (octaves - 1))) + 1)
    gw = max(2, math.ceil(width / (finest * 2 ** (octaves - 1))) + 1)
    field = rng.random((gh, gw), dtype=np.float32)
    for k in range(1, octaves):
        gh, gw = 2 * gh - 1, 2 * gw - 1
        field = cv2.resize(field, (gw, gh), interpolation=cv2.INTER_LINEAR if k < octaves - 2 else cv2.INTER_CUBIC)
        field += np.float32(0.5**(roughness * k)) * rng.random((gh, gw), dtype=np.float32)
    field = cv2.resize(field, (width, height), interpolation=cv2.INTER_CUBIC)
    lo, hi = float(field.min()), float(field.max())
    return (field - np.float32(lo)) * np.float32(1.0 / max(hi - lo, 1e-6))


def _coords(height: int, width: int, angle: float) -> tuple[np.ndarray, np.ndarray]:
    x = np.arange(width, dtype=np.float32)[None, :]
    y = np.arange(height, dtype=np.float32)[:, None]
    c, s = np.float32(math.cos(angle)), np.float32(math.sin(angle))
    return x * c + y * s, y * c - x * s


def _stripes(rng, h, w):
    period = _log_uniform(rng, 3.0, 80.0)
    u, _ = _coords(h, w, rng.uniform(0, math.pi))
    phase = u * np.float32(2 * math.pi / period) + np.float32(rng.uniform(0, 2 * math.pi))
    if rng.random() < 0.4:  # wavy stripes
        phase += np.float32(rng.uniform(1.0, 6.0)) * fractal_noise(rng, h, w, max(8.0, 4 * period), octaves=2)
    wave = np.sin(phase)
    sharp = rng.uniform(1.0, max(1.0, min(6.0, period / 2)))  # > 1: squarer waves, edges still ≥ ~1.5 px
    if sharp > 1.2:
        wave = np.clip(wave * np.float32(sharp), -1.0, 1.0)
    return np.float32(0.5) + np.float32(0.5) * wave


def _checker(rng, h, w):
    p = _log_uniform(rng, 4.0, 60.0)
    q = p * rng.uniform(0.7, 1.4)
    u, v = _coords(h, w, rng.uniform(0, math.pi / 2))
    prod = np.sin(u * np.float32(math.pi / p)) * np.sin(v * np.float32(math.pi / q))
    sharp = rng.uniform(1.0, min(8.0, p / 1.5))
    return np.float32(0.5) + np.float32(0.5) * np.clip(prod * np.float32(sharp), -1.0, 1.0)


def _blobs(rng, h, w):
    canvas = np.full((h, w), int(rng.integers(0, 256)), np.uint8)
    r_min = _log_uniform(rng, 1.5, 12.0)
    r_max = r_min * _log_uniform(rng, 1.5, 12.0)
    mean_area = math.pi * r_min * r_max
    n = int(min(200, max(3, rng.uniform(0.2, 1.0) * h * w / mean_area)))
    radii = np.exp(rng.uniform(math.log(r_min), math.log(r_max), n))
    cx = rng.uniform(-r_max, w + r_max, n)
    cy = rng.uniform(-r_max, h + r_max, n)
    levels = rng.integers(0, 256, n)
    aspect = rng.uniform(0.4, 1.0, n)
    angles = rng.uniform(0, 180, n)
    for i in range(n):  # one cv2 call per blob (≤ 200), not per pixel
        centre = (int(cx[i] * 16), int(cy[i] * 16))
        axes = (max(1, int(radii[i] * 16)), max(1, int(radii[i] * aspect[i] * 16)))
        cv2.ellipse(canvas, centre, axes, float(angles[i]), 0, 360, int(levels[i]), -1, cv2.LINE_AA, 4)
    return canvas.astype(np.float32) * np.float32(1 / 255)


def _tiles(rng, h, w):
    ph, pw = int(rng.integers(8, 64)), int(rng.integers(8, 64))
    octaves = int(rng.integers(2, 4))
    motif = fractal_noise(rng, ph, pw, rng.uniform(2.0, 5.0), octaves=octaves, roughness=rng.uniform(0.3, 1.0))
    reps = (h // ph + 2, w // pw + 2)
    oy, ox = int(rng.integers(0, ph)), int(rng.integers(0, pw))
    return np.tile(motif, reps)[oy : oy + h, ox : ox + w]


def _gradient(rng, h, w):
    u, _ = _coords(h, w, rng.uniform(0, 2 * math.pi))
    span = max(float(np.ptp(u)), 1.0) * rng.uniform(1.0, 3.0)
    return (u - np.float32(u.min())) * np.float32(1.0 / span)


def _scalar_field(rng, kind, h, w):
    if kind in ("noise", "colour_noise"):  # as a scalar field, colour noise is noise
        return fractal_noise(rng, h, w, _log_uniform(rng, 2.0, 16.0), int(rng.integers(3, 7)), rng.uniform(0.3, 0.9))
    if kind == "stripes":
        return _stripes(rng, h, w)
    if kind == "checker":
        return _checker(rng, h, w)
    if kind == "blobs":
        return _blobs(rng, h, w)
    if kind == "tiles":
        return _tiles(rng, h, w)
    if kind == "gradient":
        return _gradient(rng, h, w)
    if kind == "flat":
        return np.full((h, w), 0.5, np.float32)
    raise ValueError(f"unknown texture kind '{kind}'; known kinds: {', '.join(KINDS)}")


def choose_kind(rng: np.random.Generator, low_texture_prob: float = 0.12, repetitive_prob: float = 0.2) -> str:
    """Draw a procedural kind: low-texture with ``low_texture_prob``, repetitive with
    ``repetitive_prob``, otherwise irregular (noise, colour noise, blobs)."""
    u = rng.random()
    if u < low_texture_prob:
        group = LOW_TEXTURE_KINDS
    else:
        group = REPETITIVE_KINDS if u < low_texture_prob + repetitive_prob else IRREGULAR_KINDS
    return group[int(rng.integers(len(group)))]


def procedural_texture(
    rng: np.random.Generator,
    height: int,
    width: int,
    kind: str | None = None,
    brightness: float = 1.0,
    low_texture_prob: float = 0.12,
    repetitive_prob: float = 0.2,
) -> np.ndarray:
    """A random procedural texture image.

    Args:
        rng: the random generator.
        height, width: size in pixels (≥ 1).
        kind: one of :data:`KINDS`, or None to draw one with :func:`choose_kind`.
        brightness: multiplies the colours (the surface's shading).
        low_texture_prob, repetitive_prob: passed to :func:`choose_kind`.

    Returns:
        (height, width, 3) uint8 RGB.
    """
    h, w = max(1, int(height)), max(1, int(width))
    kind = kind or choose_kind(rng, low_texture_prob, repetitive_prob)
    if kind == "colour_noise":  # three independent fields: colours off any one palette curve
        chans = []
        for _ in range(3):
            t = fractal_noise(rng, h, w, _log_uniform(rng, 2.0, 16.0), int(rng.integers(3, 6)), rng.uniform(0.4, 1.0))
            lo, hi = np.sort(rng.uniform(0, 255, 2)) * brightness
            chans.append(cv2.convertScaleAbs(t, alpha=hi - lo, beta=lo))
        return cv2.merge(chans)
    low = kind in LOW_TEXTURE_KINDS
    t = _scalar_field(rng, kind, h, w)
    if not low and rng.random() < 0.35:  # a second pattern on top
        t = t + np.float32(rng.uniform(0.1, 0.5)) * (_scalar_field(rng, choose_kind(rng, 0.0, 0.4), h, w) - t)
    grain = _log_uniform(rng, 0.01, 0.05) if low else (_log_uniform(rng, 0.01, 0.12) if rng.random() < 0.7 else 0.0)
    if grain > 0:
        t = t + np.float32(grain) * (fractal_noise(rng, h, w, rng.uniform(1.5, 3.0), octaves=2) - np.float32(0.5))
    contrast = rng.uniform(0.05, 0.3) if low else rng.uniform(0.3, 1.0)
    if low:  # grain must survive the palette: keep the full 0..255 index range, low colour contrast
        t = t * np.float32(1.0 / (1.0 + 2 * grain))
    index = cv2.convertScaleAbs(t, alpha=255.0)  # saturates to 0..255
    return cv2.LUT(cv2.merge((index, index, index)), random_palette(rng, contrast, brightness))


def photo_texture(
    rng: np.random.Generator,
    photo: np.ndarray,
    domain: tuple[float, float, float, float],
    zoom: tuple[float, float] = (0.5, 2.0),
    brightness: float = 1.0,
    max_angle: float = math.pi,
    max_cover_zoom: float = 3.0,
) -> Texture:
    """A random crop of a photograph, scaled, rotated, maybe mirrored and colour-shifted.

    The zoom is raised (up to ``max_cover_zoom``) where needed for the crop to cover the whole
    ``domain``; beyond that the photo repeats mirrored.

    Args:
        rng: the random generator.
        photo: (h, w, 3) uint8 RGB.
        domain: the left-view box (x0, y0, x1, y1) of the surface points to cover, pixels.
        zoom: range of view pixels per photo pixel (log-uniform). Minified photos are taken
            from a ``cv2.pyrDown`` level so that bilinear sampling does not alias.
        brightness: multiplies the colours (the surface's shading).
        max_angle: rotation drawn in [−max_angle, max_angle], radians.
        max_cover_zoom: the largest zoom used to make the crop cover the domain.

    Returns:
        The :class:`Texture`.
    """
    x0, y0, x1, y1 = domain
    dw, dh = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
    ph, pw = photo.shape[:2]
    angle = rng.uniform(-max_angle, max_angle)
    c, s = abs(math.cos(angle)), abs(math.sin(angle))
    cover = max((c * dw + s * dh) / pw, (s * dw + c * dh) / ph)  # the zoom at which the crop just fits
    z = max(_log_uniform(rng, *zoom), min(cover, max_cover_zoom))
    image, step = photo, 1.0 / z  # photo pixels per view pixel
    while step > 1.25 and min(image.shape[:2]) >= 64:
        image = cv2.pyrDown(image)
        step /= 2
    ih, iw = image.shape[:2]
    a = step * np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    if rng.random() < 0.5:
        a[:, 0] = -a[:, 0]
    half_w, half_h = step * (c * dw + s * dh) / 2, step * (s * dw + c * dh) / 2  # the crop's half extent
    target = np.array([
        rng.uniform(half_w, iw - 1 - half_w) if iw - 1 > 2 * half_w else (iw - 1) / 2,
        rng.uniform(half_h, ih - 1 - half_h) if ih - 1 > 2 * half_h else (ih - 1) / 2,
    ])  # fmt: skip
    affine = np.concatenate([a, (target - a @ np.array([(x0 + x1) / 2, (y0 + y1) / 2]))[:, None]], axis=1)
    gains = rng.uniform(0.75, 1.25, 3) * rng.uniform(0.8, 1.2)
    mix = np.diag(gains)
    if rng.random() < 0.3:
        mix = mix[rng.permutation(3)]
    saturation = rng.uniform(0.5, 1.2)
    mix = saturation * mix + (1 - saturation) * np.full((3, 3), 1 / 3) @ mix
    colour = np.concatenate([brightness * mix, rng.uniform(-20, 20, (3, 1))], axis=1)
    return Texture(np.ascontiguousarray(image), affine, colour.astype(np.float32))


def load_photos(folder: str | Path, max_side: int = 512) -> list[np.ndarray]:
    """Read every image in ``folder`` (not recursive) for photo textures.

    Args:
        folder: a folder of photographs (PNG, JPEG, …); other files are skipped, as are images
            OpenCV cannot decode.
        max_side: larger images are shrunk (area interpolation) to this longest side, pixels.

    Returns:
        (h, w, 3) uint8 RGB arrays (greyscale files become three equal channels), sorted by file name.

    Raises:
        DataError: naming the folder when it is missing or holds no readable image.
    """
    path = Path(folder)
    if not path.is_dir():
        raise DataError(f"{path}: texture folder not found")
    photos = []
    for file in sorted(path.iterdir()):
        if not file.is_file() or file.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        img = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if img is None or min(img.shape[:2]) < 2:
            continue
        side = max(img.shape[:2])
        if side > max_side:
            f = max_side / side
            size = (max(2, round(img.shape[1] * f)), max(2, round(img.shape[0] * f)))
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        photos.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    if not photos:
        raise DataError(f"{path}: no readable images ({', '.join(IMAGE_SUFFIXES)}) in the texture folder")
    return photos
