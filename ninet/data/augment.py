"""Training augmentation, applied consistently to images, disparity, normals and masks.

Order: optional scaling (disparity values rescaled), random crop (padding with invalid pixels if the
image is smaller), asymmetric colour jitter, optional occluding patch on the right view. No
horizontal flip: flipping a pair would need the views swapped and mirrored.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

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
    eraser: probability of pasting a mean-colour patch into the right view (simulated occlusion).
    """

    crop: tuple[int, int] | None = (320, 640)
    scale: tuple[float, float] | None = None
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    gamma: tuple[float, float] = (0.8, 1.2)
    asymmetric: float = 0.2
    eraser: float = 0.0

    def __call__(self, arrays: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        out = dict(arrays)
        if self.scale is not None:
            out = rescale(out, float(rng.uniform(*self.scale)))
        if self.crop is not None:
            out = random_crop(out, self.crop, rng)
        left_params = self._jitter_params(rng)
        right_params = self._jitter_params(rng) if rng.random() < self.asymmetric else left_params
        out["left"], out["right"] = jitter(out["left"], left_params), jitter(out["right"], right_params)
        if self.eraser > 0 and rng.random() < self.eraser:
            out["right"] = erase_patch(out["right"], rng)
        return out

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
