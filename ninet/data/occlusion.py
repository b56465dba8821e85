"""Occlusion ground truth where a dataset ships no mask: KITTI's two ground truths, or a left-right check.

Every sample names where its occlusion mask came from (:attr:`ninet.data.sample.StereoSample.occlusion_source`),
first source that applies:

- ``dataset``: the dataset's own mask (Scene Flow / folder ``occlusion*/`` maps, synthetic scenes,
  Middlebury 2014 ``mask0nocc``, Middlebury v2 ``all`` minus ``nonocc``);
- ``kitti-noc``: KITTI's ``disp_noc`` beside ``disp_occ`` (:func:`kitti_occlusion`: occluded = in
  ``disp_occ`` but not in ``disp_noc``; with a ``@noc`` spec every pixel with ground truth is visible);
- ``lr-right-gt``: a left-right check (:func:`lr_occlusion`) against the right view's ground truth where
  the dataset ships one (Scene Flow / folder ``…/right/`` beside ``…/left/``, Middlebury ``disp6``/``disp1``);
- ``lr-left-gt``: the same check against the left ground truth warped into the right view, where that
  ground truth is dense (≥ :data:`DENSE_GT_FRACTION` of the pixels);
- ``none``: unknown (e.g. sparse KITTI ground truth without ``disp_noc``).

The left-right checks are computed, not read, so a dataset runs them only when asked
(:attr:`ninet.data.base.PairDataset.derive_occlusion`, which ``ninet eval`` sets); training never needs them.
"""

from __future__ import annotations

import numpy as np

#: a left-right ground-truth check flags a pixel whose disparities differ by more than this, px
LR_THRESHOLD_PX = 1.0
#: a left ground truth this dense (share of pixels valid) supports the warp-based check
DENSE_GT_FRACTION = 0.9
#: the values of ``occlusion_source``, in the order they are tried
SOURCES = ("dataset", "kitti-noc", "lr-right-gt", "lr-left-gt", "none")


def kitti_occlusion(valid: np.ndarray, noc_valid: np.ndarray) -> np.ndarray:
    """KITTI occlusion: (H, W) bool, pixels with ``disp_occ`` ground truth (``valid``) but none in ``disp_noc``."""
    return valid & ~noc_valid


def lr_occlusion(
    disparity: np.ndarray,
    valid: np.ndarray,
    right_disparity: np.ndarray | None = None,
    right_valid: np.ndarray | None = None,
    threshold: float = LR_THRESHOLD_PX,
) -> np.ndarray:
    """Left pixels that fail a left-right check of the ground truth: not visible in the right view.

    A left pixel x with disparity d lands at x − d in the right view. It is occluded when that is
    outside the image (x − d < −0.5), or when the right view's disparity there exceeds d by more
    than ``threshold`` px (something nearer covers it). The right view's disparity is
    ``right_disparity`` where given and valid; elsewhere it is the left ground truth forward-warped
    into the right view with a z-buffer (each valid left pixel writes its d at ⌊x − d⌋ and ⌈x − d⌉,
    the largest disparity wins), so a dense left ground truth alone suffices. With real right
    ground truth the check is two-sided: |d − d_right| > ``threshold``.

    Args:
        disparity: (H, W) left ground truth, pixels (any value where not valid).
        valid: (H, W) bool.
        right_disparity, right_valid: (H, W) the right view's ground truth (right(x) ~ left(x + d)) and
            where it is known (None: finite and > 0), or None.
        threshold: pixels.

    Returns:
        (H, W) bool, False where ``valid`` is False.

    Example:
        >>> d = np.array([[0.0, 0.0, 0.0, 2.0, 2.0, 2.0]])  # a near object at x = 3…5 hides x = 1, 2
        >>> lr_occlusion(d, np.ones((1, 6), bool)).astype(int).tolist()
        [[0, 1, 1, 0, 0, 0]]
    """
    ok = np.asarray(valid, bool)
    d = np.where(ok, disparity, 0).astype(np.float64)
    if d.ndim != 2 or ok.shape != d.shape:
        raise ValueError(f"disparity and valid: expected two (H, W) maps, got {d.shape} and {ok.shape}")
    h, w = d.shape
    cols = np.broadcast_to(np.arange(w, dtype=np.float64), (h, w))
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    target = cols - d
    # z-buffer: the largest left disparity that lands on each right pixel
    zbuf = np.full(h * w, -np.inf)
    for landing in (np.floor(target), np.ceil(target)):
        inside = ok & (landing >= 0) & (landing <= w - 1)
        np.maximum.at(zbuf, rows[inside] * w + landing[inside].astype(np.int64), d[inside])
    own = np.round(target)
    out_of_view = (own < 0) | (own > w - 1)
    own_index = rows * w + np.clip(own, 0, w - 1).astype(np.int64)
    covered = (zbuf[own_index] - d) > threshold
    occluded = out_of_view | covered
    if right_disparity is not None:
        dr = np.asarray(right_disparity, np.float64)
        okr = np.isfinite(dr) & (dr > 0) if right_valid is None else np.asarray(right_valid, bool)
        if dr.shape != d.shape or okr.shape != d.shape:
            raise ValueError(f"right ground truth: expected ({h}, {w}) maps, got {dr.shape} and {okr.shape}")
        mismatch = np.abs(d - dr.reshape(-1)[own_index]) > threshold
        occluded = out_of_view | np.where(okr.reshape(-1)[own_index], mismatch, covered)
    return occluded & ok


def derived_occlusion(
    disparity: np.ndarray, valid: np.ndarray, right: tuple[np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, str] | None:
    """The left-right check that applies (module docstring): ``(mask (H, W) bool, source)``, or None.

    Args:
        disparity, valid: (H, W) left ground truth (pixels) and where it is known.
        right: the right view's ground truth and its valid mask, (H, W) each, or None.
    """
    if right is not None:
        return lr_occlusion(disparity, valid, *right), "lr-right-gt"
    # the share in float32, as the sample's float tensor would give it
    if np.float32(np.count_nonzero(valid)) / np.float32(valid.size) >= np.float32(DENSE_GT_FRACTION):
        return lr_occlusion(disparity, valid), "lr-left-gt"
    return None
