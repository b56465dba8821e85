"""The §13 disparity metrics as *sums* that add up exactly over images: one kernel for EPE, RMSE, bad-τ and D1.

:func:`masked_sums` is the kernel: for each image and each of its masks (the evaluated pixels, or the
regions of :mod:`ninet.eval.regions`) it returns the pixel count, Σ|Δ|, Σ Δ², the bad-τ counts and the
KITTI D1 count, as one matrix product per image. Everything else is built on it:
:func:`disparity_errors` (a batch, one mask per image: training validation), :func:`image_sums` (one
image, many regions, and normal angles: ``ninet eval``), and the accumulators of
:mod:`ninet.eval.accumulate`. Sums, never per-image means, so a dataset's figures are the pixel-weighted
figures of the union of its images; :func:`finalize` turns one set of sums into the reported metrics.

Metrics (:data:`METRICS`): ``epe`` (mean |Δ| over the evaluated pixels, px: Middlebury v3's ``avgerr``
is this same number, so it is not reported twice), ``rmse`` (√mean Δ², px: Middlebury's ``rms``), ``bad1`` … ``bad4`` (% with |Δ| > 1, 2, 3, 4 px: the paper's P1, Bad2.0, P3, Bad4.0),
``d1`` (KITTI: % with |Δ| > 3 px and |Δ| > 5 % of the ground truth), ``pixels``; where normal ground
truth exists ``normal_mean`` and ``normal_median`` (angular error, degrees) and ``normal_pixels``.

Errors are compared in the inputs' precision (at least float32, like the KITTI devkit's ``float``), the
thresholds are strict (``>``), as in the devkit and Middlebury's bad-τ, and sums are float64 (counts stay
exact). D1 follows the devkit to the bit: the error and its ratio to the ground truth in float32, the
ratio compared against 0.05 in float64 (the devkit's ``double`` literal ``REL_THRESH``), so a ratio that
rounds to exactly 0.05f (ground truth 80 px, error 4 px) is an outlier, as on the KITTI server.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ninet.errors import ShapeError
from ninet.eval.angles import angle_histogram, histogram_median, normal_angles
from ninet.eval.regions import as_plane, same_size
from ninet.shapes import check_shapes

#: bad-τ thresholds, pixels: ``bad1`` (P1), ``bad2`` (Bad2.0), ``bad3`` (P3), ``bad4`` (Bad4.0)
BAD_THRESHOLDS: dict[str, float] = {"bad1": 1.0, "bad2": 2.0, "bad3": 3.0, "bad4": 4.0}
#: KITTI D1: an outlier has an error > 3 px *and* > 5 % of the ground truth (devkit ``ABS_THRESH``, ``REL_THRESH``)
D1_ABS_THRESHOLD = 3.0
D1_REL_THRESHOLD = 0.05
#: the sums of :func:`masked_sums`, in its last dimension's order
SUM_KEYS: tuple[str, ...] = ("count", "abs_err_sum", "sq_err_sum", *BAD_THRESHOLDS, "d1")
#: the sums that are not pixel counts
_ERROR_SUMS = ("abs_err_sum", "sq_err_sum")
#: the reported metrics of a region, in report order
METRICS: tuple[str, ...] = (
    "epe",
    "rmse",
    *BAD_THRESHOLDS,
    "d1",
    "pixels",
    "normal_mean",
    "normal_median",
    "normal_pixels",
)


def d1_outliers(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """KITTI D1 outliers, as the devkit decides them: |Δ| > 3 px and |Δ| / |d_gt| > 5 %.

    Args:
        pred, target: (…) disparity, pixels (same shape).
        valid: (…) bool.

    Returns:
        (…) bool, False where not valid.

    Example:
        >>> d1_outliers(torch.tensor([76.0, 77.0]), torch.tensor([80.0, 80.0]), torch.tensor([True, True])).tolist()
        [True, False]
    """
    err = (pred.float() - target.float()).abs()  # the devkit's float arithmetic
    ratio = err / torch.where(valid, target.float().abs(), torch.ones_like(err))
    return valid & (err > D1_ABS_THRESHOLD) & (ratio.double() > D1_REL_THRESHOLD)  # float promoted to double, as in C++


def masked_sums(pred: torch.Tensor, target: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """The kernel: per image and per mask, the sums of :data:`SUM_KEYS`.

    With Δ = |pred − target|: ``count`` = #mask, ``abs_err_sum`` = Σ Δ (px), ``sq_err_sum`` = Σ Δ² (px²),
    ``bad<τ>`` = #(Δ > τ) for τ = 1, 2, 3, 4 px, ``d1`` = #(:func:`d1_outliers`), each over the mask's pixels.

    Args:
        pred: (B, H, W) disparity, pixels.
        target: (B, H, W) ground truth, pixels; any value (NaN included) outside every mask.
        masks: (B, R, H, W) bool, R masks per image (they may overlap).

    Returns:
        (B, R, len(SUM_KEYS)) float64 on ``pred``'s device; the counts are exact integers.
    """
    b, r = masks.shape[:2]
    dtype = torch.promote_types(torch.promote_types(pred.dtype, target.dtype), torch.float32)
    union = masks.any(1)
    # invalid pixels (and their NaNs) never reach a sum
    err = torch.where(union, (pred.to(dtype) - target.to(dtype)).abs(), torch.zeros((), dtype=dtype, device=pred.device))
    err64 = err.double()
    stats = [torch.ones_like(err64), err64, err64.square()]
    stats += [(err > tau).double() for tau in BAD_THRESHOLDS.values()]
    stats.append(d1_outliers(pred, target, union).double())
    table = torch.stack(stats, -1).view(b, -1, len(stats))
    weights = masks.reshape(b, r, -1).double()
    # one (masks × pixels) @ (pixels × statistics) product per image
    return torch.stack([w @ t for w, t in zip(weights, table)]) if b else table.new_zeros(0, r, len(stats))


def disparity_errors(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-image error sums over the valid pixels (:func:`masked_sums` with one mask per image).

    Args:
        pred: (B, 1, H, W) predicted disparity, pixels.
        target: (B, 1, H, W) ground-truth disparity, pixels; any value (NaN included) where not valid.
        valid: (B, 1, H, W) bool, the pixels evaluated.

    Returns:
        ``{key: (B,) tensor}`` for each of :data:`SUM_KEYS`, on ``pred``'s device: ``count`` and the
        bad/d1 counts int64, ``abs_err_sum`` (px) and ``sq_err_sum`` (px²) float64.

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
    table = masked_sums(pred[:, 0], target[:, 0], valid)[:, 0]
    return {key: table[:, i] if key in _ERROR_SUMS else table[:, i].round().long() for i, key in enumerate(SUM_KEYS)}


def image_sums(
    pred: torch.Tensor,
    target: torch.Tensor,
    regions: dict[str, torch.Tensor],
    pred_normals: torch.Tensor | None = None,
    gt_normals: torch.Tensor | None = None,
    normal_valid: torch.Tensor | None = None,
) -> dict[str, dict[str, Any]]:
    """One image's per-region sums (:func:`masked_sums`), to be added with :class:`~ninet.eval.accumulate.RegionAccumulator`.

    Args:
        pred, target: (1, H, W) or (H, W) disparity, pixels.
        regions: ``{name: mask}`` from :func:`ninet.eval.regions.region_masks`, same shape.
        pred_normals, gt_normals: (3, H, W) disparity-space normals, or None (no normal metrics).
        normal_valid: (1, H, W) or (H, W) bool, where ``gt_normals`` is ground truth.

    Returns:
        ``{region: sums}``: :data:`SUM_KEYS` (``abs_err_sum`` px, ``sq_err_sum`` px², the rest counts, int);
        with normals also ``normal_count``, ``normal_sum`` (degrees) and ``normal_hist`` (int64 histogram
        of angles, :func:`ninet.eval.angles.angle_histogram`).

    Example:
        >>> s = image_sums(torch.tensor([[2.0, 9.0]]), torch.tensor([[1.0, 1.0]]), {"all": torch.tensor([[True, True]])})
        >>> s["all"]["count"], s["all"]["abs_err_sum"], s["all"]["bad4"], s["all"]["d1"]
        (2, 9.0, 1, 1)
    """
    p, t = as_plane("pred", pred), as_plane("target", target)
    same_size(pred=p, target=t)
    names = list(regions)
    masks = [as_plane(name, regions[name]) for name in names]
    same_size(pred=p, **dict(zip(names, masks)))
    if not names:
        return {}
    table = masked_sums(p[None], t[None], torch.stack(masks)[None])[0].tolist()
    angles = nvalid = None
    if pred_normals is not None and gt_normals is not None:
        angles = normal_angles(pred_normals, gt_normals)
        nvalid = as_plane("normal_valid", normal_valid) if normal_valid is not None else torch.ones_like(t, dtype=torch.bool)
        same_size(pred=p, normals=angles, normal_valid=nvalid)
    out: dict[str, dict[str, Any]] = {}
    for name, mask, values in zip(names, masks, table):
        sums: dict[str, Any] = {key: value if key in _ERROR_SUMS else round(value) for key, value in zip(SUM_KEYS, values)}
        if angles is not None:
            chosen = angles[mask & nvalid]
            sums["normal_count"] = int(chosen.numel())
            sums["normal_sum"] = float(chosen.sum())
            sums["normal_hist"] = angle_histogram(chosen)
        out[name] = sums
    return out


def finalize(sums: dict[str, Any]) -> dict[str, float | int | None]:
    """One set of sums → its metrics (:data:`METRICS`); None (never NaN) where nothing was counted.

    Example:
        >>> m = finalize({"count": 2, "abs_err_sum": 3.0, "sq_err_sum": 5.0, "bad1": 1, "bad2": 0, "bad3": 0, "bad4": 0, "d1": 0})
        >>> m["epe"], round(m["rmse"], 4), m["bad1"], m["pixels"]
        (1.5, 1.5811, 50.0, 2)
    """
    n = int(sums.get("count", 0))
    out: dict[str, float | int | None] = {}
    if n:
        out["epe"] = sums["abs_err_sum"] / n
        out["rmse"] = math.sqrt(sums["sq_err_sum"] / n)
        for key in (*BAD_THRESHOLDS, "d1"):
            out[key] = 100.0 * sums[key] / n
    else:
        out.update({key: None for key in ("epe", "rmse", *BAD_THRESHOLDS, "d1")})
    out["pixels"] = n
    if "normal_count" in sums:
        nn = int(sums["normal_count"])
        out["normal_mean"] = sums["normal_sum"] / nn if nn else None
        out["normal_median"] = histogram_median(sums["normal_hist"]) if nn else None
        out["normal_pixels"] = nn
    return out
