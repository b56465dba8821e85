"""Disparity metrics of §13: EPE, RMSE, bad-τ and KITTI D1, accumulated exactly over images.

:func:`disparity_errors` returns per-image *sums* (pixel counts, error sums), never per-image
means, so that any number of batches and images add up to exactly the pixel-weighted figures of
their union; :class:`MetricAccumulator` keeps those sums and turns them into the reported numbers.
A new metric is a new key of :func:`disparity_errors` (a per-image sum) plus its line in
:meth:`MetricAccumulator.compute`.

Errors are compared in the inputs' precision (at least float32, like the KITTI devkit's
``float``), and the thresholds are strict (``>``), as in the devkit and Middlebury's bad-τ.
Sums are accumulated in float64.
"""

from __future__ import annotations

import math

import torch

from ninet.errors import ShapeError
from ninet.shapes import check_shapes

#: bad-τ thresholds, pixels: ``bad1`` (P1), ``bad2`` (Bad2.0), ``bad3`` (P3), ``bad4`` (Bad4.0)
BAD_THRESHOLDS: dict[str, float] = {"bad1": 1.0, "bad2": 2.0, "bad3": 3.0, "bad4": 4.0}

#: KITTI D1: an outlier has an error > 3 px *and* > 5 % of the ground truth (devkit ``ABS_THRESH``, ``REL_THRESH``)
D1_ABS_THRESHOLD = 3.0
D1_REL_THRESHOLD = 0.05

#: the per-image sums of :func:`disparity_errors`
ERROR_KEYS: tuple[str, ...] = ("count", "abs_err_sum", "sq_err_sum", *BAD_THRESHOLDS, "d1")


def disparity_errors(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-image error sums over the valid pixels (§13), to be accumulated.

    With Δ = |pred − target| over the valid pixels: ``count`` = #valid, ``abs_err_sum`` = Σ Δ,
    ``sq_err_sum`` = Σ Δ², ``bad<τ>`` = #(Δ > τ) for τ = 1, 2, 3, 4 px, and ``d1`` = #(Δ > 3 px and
    Δ / |target| > 5 %), the KITTI 2015 devkit's outlier rule.

    Args:
        pred: (B, 1, H, W) predicted disparity, pixels.
        target: (B, 1, H, W) ground-truth disparity, pixels; any value (NaN included) where not valid.
        valid: (B, 1, H, W) bool, the pixels evaluated.

    Returns:
        ``{key: (B,) tensor}`` on ``pred``'s device: ``count`` and the bad/d1 counts int64,
        ``abs_err_sum`` (px) and ``sq_err_sum`` (px²) float64.

    Raises:
        ShapeError: for mismatched shapes or a non-bool ``valid``.

    Example:
        >>> pred, target = torch.tensor([[1.0, 5.0]]).view(1, 1, 1, 2), torch.tensor([[1.5, 1.0]]).view(1, 1, 1, 2)
        >>> e = disparity_errors(pred, target, torch.ones(1, 1, 1, 2, dtype=torch.bool))
        >>> e["count"].tolist(), e["abs_err_sum"].tolist(), e["bad3"].tolist(), e["d1"].tolist()
        ([2], [4.5], [1], [1])
    """
    check_shapes(pred=(pred, "B 1 H W"), target=(target, "B 1 H W"), valid=(valid, "B 1 H W"))
    if valid.dtype != torch.bool:
        raise ShapeError(f"valid: expected a bool tensor, got {valid.dtype}")
    dtype = torch.promote_types(torch.promote_types(pred.dtype, target.dtype), torch.float32)
    pred, target = pred.to(dtype), target.to(dtype)
    err = (pred - target).abs()
    zero = torch.zeros((), dtype=dtype, device=pred.device)
    err = torch.where(valid, err, zero)  # invalid pixels (and their NaNs) never reach a sum

    def count(mask: torch.Tensor) -> torch.Tensor:
        return (mask & valid).flatten(1).sum(1)

    err64 = err.double().flatten(1)
    out = {
        "count": valid.flatten(1).sum(1),
        "abs_err_sum": err64.sum(1),
        "sq_err_sum": err64.square().sum(1),
    }
    for key, tau in BAD_THRESHOLDS.items():
        out[key] = count(err > tau)
    magnitude = torch.where(valid, target.abs(), torch.ones((), dtype=dtype, device=pred.device))
    # the devkit compares the float ratio with a double 0.05: an exact 5 % (in float) is an outlier
    out["d1"] = count((err > D1_ABS_THRESHOLD) & ((err / magnitude).double() > D1_REL_THRESHOLD))
    return out


class MetricAccumulator:
    """Pixel-weighted disparity metrics over everything passed to :meth:`update`.

    Example:
        >>> acc = MetricAccumulator()
        >>> acc.update(torch.full((2, 1, 2, 3), 10.0), torch.full((2, 1, 2, 3), 9.0), torch.ones(2, 1, 2, 3, dtype=torch.bool))
        >>> m = acc.compute()
        >>> m["epe"], m["bad1"], m["pixels"], m["images"]
        (1.0, 0.0, 12, 2)
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything updated so far."""
        self.totals: dict[str, int | float] = {key: 0 for key in ERROR_KEYS}
        self.images = 0

    def update(self, pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> None:
        """Add one batch (shapes and units as in :func:`disparity_errors`).

        Every image counts towards ``images``, also one without a valid pixel.
        """
        errors = disparity_errors(pred, target, valid)
        keys = list(errors)
        sums = torch.stack([errors[k].sum().double() for k in keys]).tolist()  # one host synchronisation
        for key, value in zip(keys, sums):
            is_count = errors[key].dtype in (torch.int64, torch.int32)
            self.totals[key] = self.totals.get(key, 0) + (round(value) if is_count else value)
        self.images += pred.shape[0]

    def compute(self) -> dict[str, float | int | None]:
        """The metrics so far.

        Returns:
            ``epe`` (mean |Δ|, px), ``rmse`` (px), ``bad1`` … ``bad4`` and ``d1`` (percent of the
            valid pixels), ``pixels`` (valid pixels, int) and ``images`` (int). With no valid
            pixel yet every metric is None (never NaN); ``pixels`` and ``images`` are still counts.
        """
        t, n = self.totals, int(self.totals["count"])
        out: dict[str, float | int | None] = {}
        if n == 0:
            out.update({key: None for key in ("epe", "rmse", *BAD_THRESHOLDS, "d1")})
        else:
            out["epe"] = t["abs_err_sum"] / n
            out["rmse"] = math.sqrt(t["sq_err_sum"] / n)
            for key in (*BAD_THRESHOLDS, "d1"):
                out[key] = 100.0 * t[key] / n
        out["pixels"] = n
        out["images"] = self.images
        return out


def summarize(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> dict[str, float | int | None]:
    """The metrics of one batch: :meth:`MetricAccumulator.compute` after one update.

    Args:
        pred, target: (B, 1, H, W) disparity, pixels.
        valid: (B, 1, H, W) bool.

    Returns:
        As :meth:`MetricAccumulator.compute`.
    """
    acc = MetricAccumulator()
    acc.update(pred, target, valid)
    return acc.compute()
