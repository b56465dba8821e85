"""Normal errors: the angle between predicted and ground-truth normals, and its exact-to-a-bin median.

The median comes from a histogram (bins of :data:`ANGLE_BIN_DEG` = 0.01°, a value is its bin centre), so
it is exact to ±0.005° and accumulates over a dataset in constant memory.
"""

from __future__ import annotations

import numpy as np
import torch

from ninet.config import NORMAL_DISPLAY_GAIN
from ninet.errors import ShapeError
from ninet.geometry import rescale_normals

#: histogram bin of normal angles, degrees (the median's resolution)
ANGLE_BIN_DEG = 0.01
ANGLE_BINS = round(180.0 / ANGLE_BIN_DEG)


def normal_angles(pred: torch.Tensor, target: torch.Tensor, pred_gain: float = 1.0, target_gain: float = 1.0) -> torch.Tensor:
    """Angle between predicted and ground-truth normals, degrees, per pixel, measured between true-derivative normals.

    Args:
        pred: (3, H, W) normals (normalised here; a zero vector gives 90°).
        target: (3, H, W) unit normals.
        pred_gain, target_gain: the kernel gain each follows (:func:`ninet.geometry.rescale_normals`): 1 for
            ground truth and predictions, ``NINetConfig.normal_gain`` for a network's raw normals.

    Returns:
        (H, W) float64 degrees in [0, 180].

    Example:
        >>> p = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).view(3, 1, 2)
        >>> normal_angles(p, torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 1, 2)).round().tolist()
        [[45.0, 45.0]]
    """
    if pred.dim() != 3 or pred.shape[0] != 3 or pred.shape != target.shape:
        raise ShapeError(f"normals: expected two (3, H, W) maps, got {tuple(pred.shape)} and {tuple(target.shape)}")
    p, t = rescale_normals(pred.double(), pred_gain, 1.0, axis=0), rescale_normals(target.double(), target_gain, 1.0, axis=0)
    p = p / torch.linalg.vector_norm(p, dim=0, keepdim=True).clamp_min(1e-12)
    t = t / torch.linalg.vector_norm(t, dim=0, keepdim=True).clamp_min(1e-12)
    return torch.rad2deg(torch.acos((p * t).sum(0).clamp(-1.0, 1.0)))


def angle_histogram(angles: torch.Tensor) -> np.ndarray:
    """(N,) degrees → (:data:`ANGLE_BINS`,) int64 counts of :data:`ANGLE_BIN_DEG`-wide bins."""
    index = torch.floor(angles.double() / ANGLE_BIN_DEG).clamp(0, ANGLE_BINS - 1).long()
    return torch.bincount(index.view(-1), minlength=ANGLE_BINS).numpy().astype(np.int64)


def histogram_median(hist: np.ndarray) -> float | None:
    """The median of the values a histogram counts (bin centres, degrees; even counts average the middle two)."""
    n = int(hist.sum())
    if n == 0:
        return None
    cum = np.cumsum(hist)
    centre = lambda rank: (int(np.searchsorted(cum, rank, side="right")) + 0.5) * ANGLE_BIN_DEG  # noqa: E731
    return 0.5 * (centre((n - 1) // 2) + centre(n // 2))


def normal_spread(normals: torch.Tensor, valid: torch.Tensor | None = None, gain: float = NORMAL_DISPLAY_GAIN) -> float | None:
    """How much the normals of one image vary: the median angle to their mean direction, degrees.

    A map of one constant normal (the collapse issue 16 describes) gives 0. Measured at the gain
    ``normals.png`` shows (:data:`ninet.config.NORMAL_DISPLAY_GAIN`, 32): at gain 1 a Middlebury
    scene's ground truth spreads 3–4°, at 32 some 50°.

    Args:
        normals: (3, H, W) true-derivative (gain 1) normals, as :class:`~ninet.io.prediction.Prediction`
            and the datasets hold them (normalised here).
        valid: (H, W) or (1, H, W) bool, the pixels to measure; None: all.
        gain: the kernel gain to measure at (:func:`ninet.geometry.rescale_normals`); 1: as given.

    Returns:
        Degrees in [0, 180], None where no pixel is valid.

    Example:
        >>> n = torch.tensor([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]).view(3, 1, 2)
        >>> normal_spread(n)
        0.0
    """
    if normals.dim() != 3 or normals.shape[0] != 3:
        raise ShapeError(f"normals: expected a (3, H, W) map, got {tuple(normals.shape)}")
    n = rescale_normals(normals.double(), 1.0, gain, axis=0).reshape(3, -1)
    if valid is not None:
        n = n[:, valid.reshape(-1).to(torch.bool)]
    if n.shape[1] == 0:
        return None
    n = n / torch.linalg.vector_norm(n, dim=0, keepdim=True).clamp_min(1e-12)
    mean = n.mean(1, keepdim=True)
    mean = mean / torch.linalg.vector_norm(mean).clamp_min(1e-12)
    return float(torch.rad2deg(torch.acos((n * mean).sum(0).clamp(-1.0, 1.0))).median())
