"""Does the confidence rank the errors? Bad-τ above and below a threshold, and sparsification curves.

Two views of one question, both on the evaluated pixels of each image, for any method that returns a
confidence map (the network's head, SGBM's 1 where it matched and 0 where a hole was filled):

- **Split at a threshold** (:data:`THRESHOLD` = 0.5): the bad-τ of the pixels above it and of the rest.
  Issue 16's bar: above has at most half the bad-2 of below (``ratio`` ≤ 0.5). Pixel counts are summed
  over a dataset, so the totals are exact over the union of the images.
- **Sparsification** (Poggi et al., "On the confidence of stereo matching in a deep-learning era",
  TPAMI 2021): keep the most confident fraction f of the pixels, f = 1/K, 2/K, … 1, and measure the bad-τ
  of what is kept. The area under that curve (``auc``, the mean over the K fractions, in %) is compared
  with the ``oracle``'s (pixels kept in order of their true error, the best any confidence can do) and
  with the bad-τ of all pixels (a confidence that knows nothing: a flat curve). Curves are per image
  and averaged over images, as that paper does. Pixels of equal confidence are kept in no particular
  order: where a fraction cuts through a tie, the count is the expected one (linear within the tie).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ninet.errors import ShapeError
from ninet.eval.sums import BAD_THRESHOLDS

#: the default bad-τ threshold, pixels: bad-2, the selection metric
TAU = BAD_THRESHOLDS["bad2"]
#: the confidence above which a pixel counts as confident
THRESHOLD = 0.5
#: fractions of a sparsification curve: 1/K … K/K
SPARSIFICATION_STEPS = 20


def _ranked_bad(confidence: np.ndarray, bad: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Bad pixels among the ``fractions`` most confident, expected over the order of tied confidences.

    Args:
        confidence: (N,) float. bad: (N,) bool. fractions: (K,) in (0, 1].

    Returns:
        (K,) float64 counts of bad pixels kept.
    """
    n = confidence.size
    order = np.argsort(-confidence, kind="stable")
    conf, bad_sorted = confidence[order], bad[order].astype(np.float64)
    # tie groups [start, end) of equal confidence; within one, bad pixels are spread evenly (expectation)
    starts = np.flatnonzero(np.r_[True, conf[1:] != conf[:-1]])
    ends = np.r_[starts[1:], n]
    group_bad = np.add.reduceat(bad_sorted, starts)
    before = np.r_[0.0, np.cumsum(group_bad)[:-1]]
    kept = fractions * n
    group = np.clip(np.searchsorted(ends, kept, side="left"), 0, len(starts) - 1)
    inside = (kept - starts[group]) / (ends[group] - starts[group])
    return before[group] + inside * group_bad[group]


def sparsification(confidence: torch.Tensor, error: torch.Tensor, tau: float = TAU, steps: int = SPARSIFICATION_STEPS) -> dict[str, np.ndarray]:
    """Sparsification curves of one image's evaluated pixels.

    Args:
        confidence: (N,) confidence of each evaluated pixel, higher = more trusted.
        error: (N,) absolute disparity error, pixels.
        tau: the bad-τ threshold, pixels.
        steps: K, the number of fractions.

    Returns:
        ``{"fractions": (K,), "curve": (K,), "oracle": (K,)}``, the curves in % bad-τ of the kept pixels.
    """
    if confidence.shape != error.shape or confidence.dim() != 1 or confidence.numel() == 0:
        raise ShapeError(f"sparsification: expected two equal non-empty (N,) vectors, got {tuple(confidence.shape)} and {tuple(error.shape)}")
    conf = confidence.detach().double().cpu().numpy()
    err = error.detach().double().cpu().numpy()
    bad = err > tau
    fractions = np.arange(1, steps + 1, dtype=np.float64) / steps
    kept = fractions * conf.size
    curve = 100.0 * _ranked_bad(conf, bad, fractions) / kept
    oracle = 100.0 * _ranked_bad(-err, bad, fractions) / kept
    return {"fractions": fractions, "curve": curve, "oracle": oracle}


def threshold_sums(confidence: torch.Tensor, error: torch.Tensor, tau: float = TAU, threshold: float = THRESHOLD) -> dict[str, float]:
    """Pixels and bad-τ pixels above and at-or-below ``threshold`` (sums, to add over images).

    Args:
        confidence, error: (N,) as in :func:`sparsification`.
    """
    high = confidence > threshold
    bad = error > tau
    return {
        "high_pixels": float(high.sum()),
        "high_bad": float((high & bad).sum()),
        "low_pixels": float((~high).sum()),
        "low_bad": float((~high & bad).sum()),
    }


class ConfidenceAccumulator:
    """Threshold sums and sparsification curves over a dataset; :meth:`compute` gives the summary.

    Args:
        tau: the bad-τ threshold, pixels (2: bad-2).
        threshold: the confidence threshold of the split.
    """

    def __init__(self, tau: float = TAU, threshold: float = THRESHOLD, steps: int = SPARSIFICATION_STEPS):
        self.tau, self.threshold, self.steps = tau, threshold, steps
        self.sums = {"high_pixels": 0.0, "high_bad": 0.0, "low_pixels": 0.0, "low_bad": 0.0}
        self.curves: list[np.ndarray] = []
        self.oracles: list[np.ndarray] = []

    def add(self, confidence: torch.Tensor, pred: torch.Tensor, target: torch.Tensor, evaluated: torch.Tensor) -> dict[str, float]:
        """Add one image: maps of one shape ((1, H, W) or (H, W)); returns this image's :func:`summary`."""
        if not confidence.shape == pred.shape == target.shape == evaluated.shape:
            raise ShapeError(
                f"confidence {tuple(confidence.shape)}, prediction {tuple(pred.shape)}, ground truth"
                f" {tuple(target.shape)} and mask {tuple(evaluated.shape)} must have one shape"
            )
        conf, error = confidence[evaluated].double(), (pred[evaluated].double() - target[evaluated].double()).abs()
        sums = threshold_sums(conf, error, self.tau, self.threshold)
        for key, value in sums.items():
            self.sums[key] += value
        curves = sparsification(conf, error, self.tau, self.steps)
        self.curves.append(curves["curve"])
        self.oracles.append(curves["oracle"])
        return summary(sums, [curves["curve"]], [curves["oracle"]], self.threshold, self.tau)

    def compute(self) -> dict[str, Any] | None:
        """The dataset's :func:`summary`, None before any image."""
        if not self.curves:
            return None
        return summary(self.sums, self.curves, self.oracles, self.threshold, self.tau)


def summary(sums: dict[str, float], curves: list[np.ndarray], oracles: list[np.ndarray], threshold: float, tau: float) -> dict[str, Any]:
    """Threshold split and sparsification AUCs from summed counts and per-image curves.

    Returns:
        ``threshold``, ``tau``, ``high_share`` (% of the pixels above the threshold), ``high_bad``/``low_bad``
        (bad-τ % of each side, None where a side is empty), ``ratio`` (high_bad / low_bad), ``auc``,
        ``oracle_auc`` (mean of the per-image curves' means, %), ``bad`` (mean per-image bad-τ %: the AUC
        of a confidence that ranks nothing), ``curve`` (the mean curve, %, for pictures), ``images``.
    """
    rate = lambda bad, pixels: 100.0 * bad / pixels if pixels else None  # noqa: E731
    high, low = rate(sums["high_bad"], sums["high_pixels"]), rate(sums["low_bad"], sums["low_pixels"])
    total = sums["high_pixels"] + sums["low_pixels"]
    mean_curve = np.mean(np.stack(curves), 0)
    return {
        "threshold": threshold,
        "tau": tau,
        "high_share": 100.0 * sums["high_pixels"] / total if total else None,
        "high_bad": high,
        "low_bad": low,
        "ratio": high / low if high is not None and low else None,
        "auc": float(np.mean([c.mean() for c in curves])),
        "oracle_auc": float(np.mean([o.mean() for o in oracles])),
        "bad": float(np.mean([c[-1] for c in curves])),
        "curve": [float(v) for v in mean_curve],
        "images": len(curves),
    }
