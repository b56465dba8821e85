"""Training augmentation, applied consistently to images, disparity, normals and masks.

Order: optional scaling (disparity values rescaled), random crop (padding with invalid pixels if the
image is smaller), asymmetric colour jitter, then the camera effects that are off by default and
drawn per view where a real rig's two cameras differ: greyscale (both views: one camera model),
Gaussian blur, sensor noise, JPEG re-encoding, a small vertical misalignment of the right view
(imperfect rectification; the left view and its disparity stay as they are), and an occluding patch
on the right view. No horizontal flip: flipping a pair would need the views swapped and mirrored.
An effect that is off draws no random numbers, so turning one on changes no other's draws.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from ninet.errors import ConfigError
from ninet.overrides import describe, parse_field

#: per-pixel maps and how they are resampled when scaling
_MAPS = ("disparity", "valid", "normals", "normal_valid", "normal_weight", "occlusion")


@dataclass(frozen=True)
class Augment:
    """Args:
    crop: (height, width) of the random crop (paper: 320×640); None keeps the full frame.
    scale: (min, max) of a random uniform rescale (images, disparity *values*, maps); None: off.
    brightness, contrast, saturation: jitter ranges ± around 1.
    gamma: (min, max) gamma.
    asymmetric: probability that the right view gets its own jitter instead of the left's.
    greyscale: probability that both views become grey (replicated to 3 channels).
    blur: probability, per view, of a Gaussian blur with sigma in ``blur_sigma`` px.
    noise: largest std of the Gaussian sensor noise, grey levels; each view draws its std in [0, noise].
    jpeg: probability, per view, of a JPEG round trip at a quality in ``jpeg_quality``.
    vertical_shift: largest vertical offset of the right view, px (uniform in ±, sub-pixel, bilinear).
    eraser: probability of pasting a mean-colour patch into the right view (simulated occlusion).
    """

    crop: tuple[int, int] | None = (320, 640)
    scale: tuple[float, float] | None = None
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    gamma: tuple[float, float] = (0.8, 1.2)
    asymmetric: float = 0.2
    greyscale: float = 0.0
    blur: float = 0.0
    blur_sigma: tuple[float, float] = (0.3, 1.0)
    noise: float = 0.0
    jpeg: float = 0.0
    jpeg_quality: tuple[int, int] = (40, 95)
    vertical_shift: float = 0.0
    eraser: float = 0.0

    @classmethod
    def with_overrides(cls, crop: tuple[int, int] | None, overrides: dict[str, Any] | None = None) -> Augment:
        """An :class:`Augment` with ``crop`` and the fields ``overrides`` names (``ninet train --augment KEY=VALUE``).

        A range field takes ``"min:max"`` (or ``"min,max"``, or a pair; :mod:`ninet.overrides`).

        Raises:
            ConfigError: an unknown field, or a value of the wrong kind or out of range.
        """
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "crop"}
        values: dict[str, Any] = {}
        for key, value in (overrides or {}).items():
            if key not in fields:
                raise ConfigError(f"--augment {key}: unknown augmentation; known: {', '.join(fields)}")
            default, is_range = getattr(cls, key), key == "scale"
            try:
                values[key] = parse_field(default, value, is_range)
            except (TypeError, ValueError):
                raise ConfigError(f"--augment {key}={value}: expected {describe(default, is_range)}") from None
        augment = cls(crop=crop, **values)
        problem = augment.problem()
        if problem is not None:
            raise ConfigError(problem)
        return augment

    def problem(self) -> str | None:
        """The first out-of-range field as one line, or None."""
        for key in ("asymmetric", "greyscale", "blur", "jpeg", "eraser"):
            if not 0.0 <= getattr(self, key) <= 1.0:
                return f"--augment {key}={getattr(self, key)}: a probability, 0 … 1"
        for key in ("brightness", "contrast", "saturation", "noise", "vertical_shift"):
            if not 0.0 <= getattr(self, key) < 1e3:
                return f"--augment {key}={getattr(self, key)}: must be ≥ 0"
        if self.scale is not None and not 0 < self.scale[0] <= self.scale[1]:
            return f"--augment scale={self.scale}: expected 0 < min ≤ max"
        if not (0 < self.gamma[0] <= self.gamma[1] and 0 <= self.blur_sigma[0] <= self.blur_sigma[1]):
            return "--augment gamma / blur_sigma: expected 0 < min ≤ max"
        if not 1 <= self.jpeg_quality[0] <= self.jpeg_quality[1] <= 100:
            return f"--augment jpeg_quality={self.jpeg_quality}: expected 1 ≤ min ≤ max ≤ 100"
        return None

    def __call__(self, arrays: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        out = dict(arrays)
        if self.scale is not None:
            out = rescale(out, float(rng.uniform(*self.scale)))
        if self.crop is not None:
            out = random_crop(out, self.crop, rng)
        left_params = self._jitter_params(rng)
        right_params = self._jitter_params(rng) if rng.random() < self.asymmetric else left_params
        out["left"], out["right"] = jitter(out["left"], left_params), jitter(out["right"], right_params)
        out["left"], out["right"] = self._camera_effects(out["left"], out["right"], rng)
        if self.eraser > 0 and rng.random() < self.eraser:
            out["right"] = erase_patch(out["right"], rng)
        return out

    def _camera_effects(self, left: np.ndarray, right: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Greyscale, blur, noise, JPEG and the right view's vertical offset, each only where switched on."""
        if self.greyscale > 0 and rng.random() < self.greyscale:
            left, right = greyscale(left), greyscale(right)
        views = [left, right]
        for i in range(2):
            if self.blur > 0 and rng.random() < self.blur:
                views[i] = gaussian_blur(views[i], float(rng.uniform(*self.blur_sigma)))
            if self.noise > 0:
                views[i] = add_noise(views[i], float(rng.uniform(0.0, self.noise)), rng)
            if self.jpeg > 0 and rng.random() < self.jpeg:
                views[i] = jpeg_round_trip(views[i], int(rng.integers(self.jpeg_quality[0], self.jpeg_quality[1] + 1)))
        if self.vertical_shift > 0:
            views[1] = shift_vertically(views[1], float(rng.uniform(-self.vertical_shift, self.vertical_shift)))
        return views[0], views[1]

    def _jitter_params(self, rng: np.random.Generator) -> tuple[float, float, float, float]:
        return (
            float(rng.uniform(1 - self.brightness, 1 + self.brightness)),
            float(rng.uniform(1 - self.contrast, 1 + self.contrast)),
            float(rng.uniform(1 - self.saturation, 1 + self.saturation)),
            float(rng.uniform(*self.gamma)),
        )


def rescale(arrays: dict[str, Any], factor: float) -> dict[str, Any]:
    """Resize everything by ``factor``: images bilinear, maps nearest; disparity values × factor.

    Disparity-space normals are unchanged by a uniform rescale (both the gradient's numerator and
    denominator scale), so they are resampled, not recomputed.
    """
    out = dict(arrays)
    h, w = arrays["left"].shape[:2]
    size = (max(1, round(w * factor)), max(1, round(h * factor)))
    for key in ("left", "right"):
        out[key] = cv2.resize(arrays[key], size, interpolation=cv2.INTER_LINEAR)
    for key in _MAPS:
        if key in arrays:
            value = arrays[key]
            resized = cv2.resize(value.astype(np.float32) if value.dtype == bool else value, size, interpolation=cv2.INTER_NEAREST)
            out[key] = resized.astype(value.dtype)
    if "disparity" in out:
        out["disparity"] = out["disparity"] * np.float32(factor)
    if "masks" in arrays:
        out["masks"] = {k: cv2.resize(v.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool) for k, v in arrays["masks"].items()}
    return out


def random_crop(arrays: dict[str, Any], crop: tuple[int, int], rng: np.random.Generator) -> dict[str, Any]:
    """The same random ``crop`` window of every array; smaller frames are padded (padding invalid, images 0)."""
    ch, cw = crop
    h, w = arrays["left"].shape[:2]
    y = int(rng.integers(0, h - ch + 1)) if h > ch else 0
    x = int(rng.integers(0, w - cw + 1)) if w > cw else 0
    out = {}
    for key, value in arrays.items():
        if key == "masks":
            out[key] = {k: _crop(v, y, x, ch, cw) for k, v in value.items()}
        elif isinstance(value, np.ndarray) and value.shape[:2] == (h, w):
            out[key] = _crop(value, y, x, ch, cw)
        else:
            out[key] = value
    return out


def _crop(value: np.ndarray, y: int, x: int, ch: int, cw: int) -> np.ndarray:
    window = value[y : y + ch, x : x + cw]
    if window.shape[:2] == (ch, cw):
        return np.ascontiguousarray(window)
    padded = np.zeros((ch, cw, *value.shape[2:]), value.dtype)
    padded[: window.shape[0], : window.shape[1]] = window
    return padded


def jitter(image: np.ndarray, params: tuple[float, float, float, float]) -> np.ndarray:
    """Brightness, contrast, saturation, gamma on an (H, W, 3) uint8 RGB image → uint8."""
    brightness, contrast, saturation, gamma = params
    x = image.astype(np.float32) / 255.0
    x = x * brightness
    mean = x.mean()
    x = (x - mean) * contrast + mean
    grey = x @ np.array([0.299, 0.587, 0.114], np.float32)
    x = (x - grey[..., None]) * saturation + grey[..., None]
    x = np.clip(x, 0, 1) ** gamma
    return (x * 255 + 0.5).astype(np.uint8)


def erase_patch(image: np.ndarray, rng: np.random.Generator, max_frac: float = 0.2) -> np.ndarray:
    """Paste a mean-coloured rectangle (up to ``max_frac`` of each side) into ``image``."""
    h, w = image.shape[:2]
    ph, pw = int(rng.integers(h // 20 + 1, int(h * max_frac) + 2)), int(rng.integers(w // 20 + 1, int(w * max_frac) + 2))
    y, x = int(rng.integers(0, max(1, h - ph))), int(rng.integers(0, max(1, w - pw)))
    out = image.copy()
    out[y : y + ph, x : x + pw] = image.reshape(-1, 3).mean(0).astype(np.uint8)
    return out


def greyscale(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB → the same shape, every channel the BT.601 luma."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return np.repeat(grey[..., None], 3, axis=2)


def gaussian_blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W, 3) uint8 blurred by a Gaussian of ``sigma`` px (kernel ±3σ); sigma 0 returns it unchanged."""
    if sigma <= 0:
        return image
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101)


def add_noise(image: np.ndarray, std: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 plus Gaussian noise of ``std`` grey levels, rounded and clipped to 0 … 255."""
    if std <= 0:
        return image
    noisy = image.astype(np.float32) + rng.normal(0.0, std, image.shape).astype(np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def jpeg_round_trip(image: np.ndarray, quality: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB encoded as JPEG at ``quality`` (1 … 100) and decoded again."""
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError("OpenCV could not JPEG-encode an image")
    return np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])


def shift_vertically(image: np.ndarray, dy: float) -> np.ndarray:
    """(H, W, 3) uint8 whose row y shows the input's row y − ``dy`` (bilinear, edge rows replicated).

    A positive ``dy`` moves the content down: what a right camera mounted ``dy`` px higher would see.
    """
    if dy == 0:
        return image
    h, w = image.shape[:2]
    matrix = np.float32([[1, 0, 0], [0, 1, dy]])
    return cv2.warpAffine(image, matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
