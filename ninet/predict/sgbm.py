"""The SGBM backend: OpenCV semi-global matching, the classical reference beside the network and the
pseudo-normal teacher.

:class:`SGBMPredictor` runs :func:`sgbm_disparity` and fills its holes with :func:`fill_holes` (the KITTI
devkit's background interpolation), so every pixel has an estimate and its numbers compare with a dense
network's; the prediction's ``confidence`` is 1 where SGBM itself estimated the disparity and 0 where it
was filled (its mean is the raw density).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ninet.io.prediction import Prediction
from ninet.models.fill import background_fill
from ninet.models.sgbm import search_range, sgbm_disparity
from ninet.predict.base import check_max_disp, check_pair, to_uint8

#: the search range when none is given, pixels
DEFAULT_MAX_DISP = 192


def fill_holes(disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid pixels along each row with the smaller of the nearest valid values to their left
    and right (background-favouring, as the KITTI devkit interpolates); rows without any valid
    pixel take the image's median (:func:`ninet.models.fill.background_fill`). (H, W) float32 → (H, W)
    float32, dense."""
    if valid.all():
        return disparity.astype(np.float32)
    d = torch.from_numpy(np.ascontiguousarray(disparity, dtype=np.float32))[None, None]
    filled = background_fill(d, torch.from_numpy(np.ascontiguousarray(valid, dtype=bool))[None, None])
    return filled[0, 0].numpy()


class SGBMPredictor:
    """OpenCV SGBM with holes filled, as a predictor.

    Args:
        max_disp: search range in pixels (rounded up to a multiple of 16, kept below the image width);
            None: :data:`DEFAULT_MAX_DISP`.

    Attributes:
        source, device, precision, notice, normal_sigma: "OpenCV SGBM, holes filled", "cpu", None (no
            precision to choose), None, 0 (no normals).
    """

    source = "OpenCV SGBM, holes filled"
    device = "cpu"
    precision = None
    notice = None
    normal_sigma = 0.0

    def __init__(self, max_disp: float | None = None):
        self.max_disp = check_max_disp(max_disp)

    def predict(self, left: np.ndarray, right: np.ndarray, max_disp: float | None = None) -> Prediction:
        """``left``, ``right``: (H, W, 3) uint8, or float in [0, 1] (rounded to uint8), RGB of one size.

        Args:
            max_disp: this pair's search range (e.g. a Middlebury scene's ``ndisp``), pixels; None: the
                predictor's.

        Returns:
            disparity (H, W) float32 px, dense; confidence (H, W) float32, 1 where SGBM estimated, 0 where
            filled; no normals. ``seconds``: SGBM and the filling.

        Raises:
            DataError: the views differ in size, or are too narrow for SGBM.
        """
        _, width = check_pair(left, right)
        search = search_range(max_disp or self.max_disp or DEFAULT_MAX_DISP, width)
        left, right = to_uint8(left), to_uint8(right)
        start = time.perf_counter()
        raw, valid = sgbm_disparity(left, right, search)
        dense = fill_holes(raw, valid)
        return Prediction(dense, None, valid.astype(np.float32), time.perf_counter() - start)
