"""The one predictor interface: a NumPy stereo pair in, a :class:`~ninet.io.prediction.Prediction` out.

Every backend (:mod:`ninet.predict.network`, :mod:`~ninet.predict.onnx`, :mod:`~ninet.predict.sgbm`)
takes the two views as (H, W, 3) RGB arrays, either uint8 or float in [0, 1] (a dataset sample's
tensors, ``sample.left.permute(1, 2, 0).numpy()``), of any size, and returns the disparity of the
left view at that size. The helpers here are what they share: the pair check and the two conversions.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ninet.errors import ConfigError, DataError
from ninet.io.prediction import Prediction


@runtime_checkable
class Predictor(Protocol):
    """What ``infer``, ``eval``, ``bench`` and the pseudo-label jobs need of a backend.

    Attributes:
        source: what predicts, for reports ("PATH (variant V, width W)", "untrained V (lite)", …).
        device: where it runs ("cpu", or a ``torch.device``).
        precision: "fp32", "bf16", "fp16", or None where the word does not apply (SGBM).
        notice: a line worth telling the user (e.g. "no native bf16: running in fp32"), or None.
        normal_sigma: where the prediction's normals are its own disparity's (``disparity_normal_sigma``), the
            σ px of the Gaussian before them; 0: the network's normal branch, or no normals (SGBM).
    """

    source: str
    device: object
    precision: str | None
    notice: str | None
    normal_sigma: float

    def predict(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """``left``, ``right``: (H, W, 3) uint8, or float in [0, 1], RGB of one size → its :class:`Prediction`."""
        ...


def check_pair(left: np.ndarray, right: np.ndarray) -> tuple[int, int]:
    """(H, W) of a pair of (H, W, 3) images of one size.

    Raises:
        DataError: the views differ in size, or are not (H, W, 3) arrays.
    """
    for name, image in (("left", left), ("right", right)):
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
            shape = getattr(image, "shape", type(image).__name__)
            raise DataError(f"{name} view: expected an (H, W, 3) RGB array, got {shape}")
    if left.shape != right.shape:
        raise DataError(
            f"left and right views differ in size: {left.shape[1]}×{left.shape[0]} vs {right.shape[1]}×{right.shape[0]} (W×H)"
        )
    return left.shape[0], left.shape[1]


def check_max_disp(max_disp: float | None) -> float | None:
    """``max_disp`` (pixels) if it is None or a positive number.

    Raises:
        ConfigError: zero, negative or not a number (``--max-disp -5`` would mark every pixel invalid).
    """
    if max_disp is not None and not (isinstance(max_disp, (int, float)) and max_disp > 0):
        raise ConfigError(f"--max-disp {max_disp}: must be a positive number of pixels")
    return max_disp


def unit_float(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 or float in [0, 1] → (H, W, 3) float32 in [0, 1] (uint8 / 255 in float32)."""
    if image.dtype == np.uint8:
        return image.astype(np.float32) / np.float32(255)
    return image.astype(np.float32, copy=False)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 or float in [0, 1] → uint8; exact inverse of the /255 a dataset sample applies."""
    if image.dtype == np.uint8:
        return image
    return (image * 255.0).round().clip(0, 255).astype(np.uint8)
