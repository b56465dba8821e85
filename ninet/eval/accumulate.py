"""Adding sums over images: per region for ``ninet eval``, over batches for training validation.

Both accumulators keep the sums of :mod:`ninet.eval.sums` (one kernel) and report through
:func:`~ninet.eval.sums.finalize`, so a dataset's figures are exactly the pixel-weighted figures of the
union of its images, whichever path measured them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ninet.eval.regions import REGIONS
from ninet.eval.sums import SUM_KEYS, disparity_errors, finalize


class RegionAccumulator:
    """Adds :func:`~ninet.eval.sums.image_sums` over images; :meth:`compute` gives the metrics per region.

    Example:
        >>> from ninet.eval.sums import image_sums
        >>> acc = RegionAccumulator()
        >>> ok = {"all": torch.ones(1, 2, dtype=torch.bool)}
        >>> acc.add(image_sums(torch.tensor([[1.0, 3.0]]), torch.tensor([[1.0, 1.0]]), ok))
        >>> acc.add(image_sums(torch.tensor([[2.0]]), torch.tensor([[1.0]]), {"all": torch.ones(1, 1, dtype=torch.bool)}))
        >>> acc.compute()["all"]["epe"], acc.images
        (1.0, 2)
    """

    def __init__(self) -> None:
        self.totals: dict[str, dict[str, Any]] = {}
        self.images = 0

    def add(self, sums: dict[str, dict[str, Any]]) -> None:
        """Add one image's sums (any regions; a region seen first here starts at zero)."""
        for region, values in sums.items():
            total = self.totals.setdefault(region, {})
            for key, value in values.items():
                total[key] = (
                    total[key] + value if key in total else (value.copy() if isinstance(value, np.ndarray) else value)
                )
        self.images += 1

    def compute(self) -> dict[str, dict[str, float | int | None]]:
        """``{region: finalize(sums)}`` in :data:`~ninet.eval.regions.REGIONS` order."""
        order = [r for r in REGIONS if r in self.totals] + [r for r in self.totals if r not in REGIONS]
        return {region: finalize(self.totals[region]) for region in order}


class MetricAccumulator:
    """Pixel-weighted disparity metrics over every batch passed to :meth:`update` (training validation).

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
        self.totals: dict[str, int | float] = {key: 0 for key in SUM_KEYS}
        self.images = 0

    def update(self, pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> None:
        """Add one batch: ``pred``, ``target`` (B, 1, H, W) disparity, pixels; ``valid`` (B, 1, H, W) bool.

        Every image counts towards ``images``, also one without a valid pixel.
        """
        errors = disparity_errors(pred, target, valid)
        sums = torch.stack([errors[k].sum().double() for k in SUM_KEYS]).tolist()  # one host synchronisation
        for key, value in zip(SUM_KEYS, sums):
            is_count = errors[key].dtype == torch.int64
            self.totals[key] += round(value) if is_count else value
        self.images += pred.shape[0]

    def compute(self) -> dict[str, float | int | None]:
        """The metrics so far.

        Returns:
            ``epe`` (mean |Δ|, px), ``rmse`` (px), ``bad1`` … ``bad4`` and ``d1`` (percent of the
            valid pixels), ``pixels`` (valid pixels, int) and ``images`` (int). With no valid
            pixel yet every metric is None (never NaN); ``pixels`` and ``images`` are still counts.
        """
        return {**finalize(self.totals), "images": self.images}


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
