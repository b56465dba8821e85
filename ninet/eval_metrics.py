"""Benchmark metrics of §13 per region, as per-image *sums* that add up exactly over a dataset.

Regions (each a bool mask of evaluated ground-truth pixels, :data:`REGIONS`):

- ``all``: every valid ground-truth pixel (Middlebury v2: also inside ``all.png``).
- ``noc`` / ``occ``: valid and visible / occluded in the right view, where occlusion is known
  (:func:`lr_occlusion` builds it from ground truth when the dataset has no mask).
- ``border``: within ``border_px`` pixels (Chebyshev distance, default :data:`BORDER_PX` = 2) of a
  ground-truth disparity discontinuity (:func:`disparity_discontinuities`), or Middlebury's
  ``disc.png`` where the scene has one.
- ``fg`` / ``bg`` and ``noc_fg`` / ``noc_bg``: KITTI 2015 foreground (``obj_map > 0``) and background.

Metrics per region (:func:`finalize`): ``epe`` (mean |Δ|, px), ``avgerr`` (Middlebury's name for the
same number), ``rmse`` (px), ``bad1`` … ``bad4`` (% with |Δ| > 1, 2, 3, 4 px: the paper's P1, Bad2.0,
P3, Bad4.0), ``d1`` (KITTI: % with |Δ| > 3 px and |Δ| > 5 % of the ground truth, strict), ``pixels``;
where normal ground truth exists ``normal_mean`` and ``normal_median`` (angular error, degrees) and
``normal_pixels``.

Sums, not means: :func:`image_sums` returns counts, error sums and a histogram of normal angles per
region (the sums of :func:`ninet.metrics.disparity_errors`, for every region in one matrix product),
:class:`RegionAccumulator` adds them, so a dataset's figures are the pixel-weighted figures of
the union of its images. The normal median comes from that histogram (bins of
:data:`ANGLE_BIN_DEG` = 0.01°, a value is its bin centre), so it is exact to ±0.005° and
accumulates in constant memory.

D1 follows the KITTI devkit to the bit: the error and its ratio to the ground truth are computed
in float32 (the devkit's ``float``) and the ratio is compared against 0.05 in float64 (the devkit's
``double`` literal ``REL_THRESH``), so a ratio that rounds to exactly 0.05f (ground truth 80 px,
error 4 px) is an outlier, as on the KITTI server.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ninet.errors import ShapeError
from ninet.metrics import BAD_THRESHOLDS, D1_ABS_THRESHOLD, D1_REL_THRESHOLD

#: the regions, in report order
REGIONS: tuple[str, ...] = ("all", "noc", "occ", "border", "fg", "bg", "noc_fg", "noc_bg")
#: bordered pixels lie within this many pixels (Chebyshev) of a ground-truth discontinuity
BORDER_PX = 2
#: a discontinuity is a jump of more than this many pixels between 4-neighbours
JUMP_PX = 1.0
#: a left-right ground-truth check flags a pixel whose disparities differ by more than this, px
LR_THRESHOLD_PX = 1.0
#: histogram bin of normal angles, degrees (the median's resolution)
ANGLE_BIN_DEG = 0.01
ANGLE_BINS = round(180.0 / ANGLE_BIN_DEG)
#: the reported metrics of a region, in report order
METRICS: tuple[str, ...] = (
    "epe",
    "avgerr",
    "rmse",
    *BAD_THRESHOLDS,
    "d1",
    "pixels",
    "normal_mean",
    "normal_median",
    "normal_pixels",
)


def _plane(name: str, tensor: torch.Tensor) -> torch.Tensor:
    """A (H, W) or (1, H, W) map as (H, W)."""
    if not isinstance(tensor, torch.Tensor) or not (tensor.dim() == 2 or (tensor.dim() == 3 and tensor.shape[0] == 1)):
        shape = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
        raise ShapeError(f"{name}: expected a (1, H, W) or (H, W) map, got {shape}")
    return tensor.reshape(tensor.shape[-2:])


def _same_size(**planes: torch.Tensor) -> None:
    sizes = {name: tuple(p.shape) for name, p in planes.items()}
    if len(set(sizes.values())) > 1:
        raise ShapeError("maps of different sizes: " + ", ".join(f"{k} {v}" for k, v in sizes.items()))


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


def disparity_discontinuities(
    disparity: torch.Tensor, valid: torch.Tensor, border_px: int = BORDER_PX, jump_px: float = JUMP_PX
) -> torch.Tensor:
    """Pixels within ``border_px`` of a ground-truth disparity discontinuity.

    A discontinuity is a pair of valid 4-neighbours whose disparities differ by more than
    ``jump_px``; both pixels of the pair are marked, then the marks are dilated by a
    (2·border_px + 1)² square (Chebyshev distance ≤ ``border_px``).

    Args:
        disparity: (1, H, W) or (H, W) ground truth, pixels.
        valid: same shape, bool.
        border_px: dilation radius, pixels (0: only the marked pixels).
        jump_px: the jump threshold, pixels.

    Returns:
        Bool mask of the input's shape (not intersected with ``valid``).

    Example:
        >>> d = torch.tensor([[1.0, 1.0, 5.0, 5.0, 5.0, 5.0]])
        >>> disparity_discontinuities(d, torch.ones(1, 6, dtype=torch.bool), border_px=1).int().tolist()
        [[1, 1, 1, 1, 0, 0]]
    """
    if border_px < 0:
        raise ShapeError(f"border_px must be ≥ 0, got {border_px}")
    shape = disparity.shape
    d, ok = _plane("disparity", disparity).double(), _plane("valid", valid)
    _same_size(disparity=d, valid=ok)
    edge = torch.zeros_like(ok)
    jump_x = ok[:, 1:] & ok[:, :-1] & ((d[:, 1:] - d[:, :-1]).abs() > jump_px)
    jump_y = ok[1:, :] & ok[:-1, :] & ((d[1:, :] - d[:-1, :]).abs() > jump_px)
    edge[:, 1:] |= jump_x
    edge[:, :-1] |= jump_x
    edge[1:, :] |= jump_y
    edge[:-1, :] |= jump_y
    if border_px > 0:
        k = 2 * border_px + 1
        edge = F.max_pool2d(edge[None, None].float(), kernel_size=k, stride=1, padding=border_px)[0, 0] > 0
    return edge.reshape(shape)


def lr_occlusion(
    disparity: torch.Tensor,
    valid: torch.Tensor,
    right_disparity: torch.Tensor | None = None,
    right_valid: torch.Tensor | None = None,
    threshold: float = LR_THRESHOLD_PX,
) -> torch.Tensor:
    """Left pixels that fail a left-right check of the ground truth: not visible in the right view.

    A left pixel x with disparity d lands at x − d in the right view. It is occluded when that is
    outside the image (x − d < −0.5), or when the right view's disparity there exceeds d by more
    than ``threshold`` px (something nearer covers it). The right view's disparity is
    ``right_disparity`` where given and valid; elsewhere it is the left ground truth forward-warped
    into the right view with a z-buffer (each valid left pixel writes its d at ⌊x − d⌋ and ⌈x − d⌉,
    the largest disparity wins), so a dense left ground truth alone suffices. With real right
    ground truth the check is two-sided: |d − d_right| > ``threshold``.

    Args:
        disparity: (1, H, W) or (H, W) left ground truth, pixels.
        valid: same shape, bool.
        right_disparity, right_valid: the right view's ground truth (right(x) ~ left(x + d)), or None.
        threshold: pixels.

    Returns:
        Bool mask of the input's shape, False where ``valid`` is False.

    Example:
        >>> d = torch.tensor([[0.0, 0.0, 0.0, 2.0, 2.0, 2.0]])  # a near object at x = 3…5 hides x = 1, 2
        >>> lr_occlusion(d, torch.ones(1, 6, dtype=torch.bool)).int().tolist()
        [[0, 1, 1, 0, 0, 0]]
    """
    shape = disparity.shape
    d, ok = _plane("disparity", disparity).double(), _plane("valid", valid)
    _same_size(disparity=d, valid=ok)
    h, w = d.shape
    cols = torch.arange(w, dtype=torch.float64).expand(h, w)
    rows = torch.arange(h).view(h, 1).expand(h, w)
    target = cols - d
    # z-buffer: the largest left disparity that lands on each right pixel
    zbuf = torch.full((h * w,), -math.inf, dtype=torch.float64)
    for landing in (target.floor(), target.ceil()):
        inside = ok & (landing >= 0) & (landing <= w - 1)
        index = (rows[inside] * w + landing[inside].long()).view(-1)
        zbuf.scatter_reduce_(0, index, d[inside].view(-1), reduce="amax")
    own = target.round()
    out_of_view = (own < 0) | (own > w - 1)
    own_index = (rows * w + own.clamp(0, w - 1).long()).view(-1)
    covered = (zbuf[own_index].view(h, w) - d) > threshold
    occluded = out_of_view | covered
    if right_disparity is not None:
        dr = _plane("right_disparity", right_disparity).double()
        okr = _plane("right_valid", right_valid) if right_valid is not None else torch.isfinite(dr) & (dr > 0)
        _same_size(disparity=d, right_disparity=dr, right_valid=okr)
        dr_at, okr_at = dr.view(-1)[own_index].view(h, w), okr.view(-1)[own_index].view(h, w)
        mismatch = (d - dr_at).abs() > threshold
        occluded = out_of_view | torch.where(okr_at, mismatch, covered)
    return (occluded & ok).reshape(shape)


def region_masks(
    valid: torch.Tensor,
    occlusion: torch.Tensor | None = None,
    border: torch.Tensor | None = None,
    obj_map: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The evaluation regions of one image (see the module docstring), those its inputs allow.

    Args:
        valid: (1, H, W) or (H, W) bool, the evaluated ground-truth pixels (region ``all``).
        occlusion: same shape, bool, True = occluded; None when unknown (no ``noc``/``occ``).
        border: same shape, bool, near a discontinuity; None: no ``border``.
        obj_map: same shape, KITTI object ids (bool or int; > 0 = foreground); None: no ``fg``/``bg``.

    Returns:
        ``{region: mask}`` in :data:`REGIONS` order, each ⊆ ``valid``, of the input's shape.

    Example:
        >>> v = torch.tensor([[True, True, True, False]])
        >>> r = region_masks(v, occlusion=torch.tensor([[False, True, False, False]]))
        >>> {k: m.int().tolist() for k, m in r.items()}
        {'all': [[1, 1, 1, 0]], 'noc': [[1, 0, 1, 0]], 'occ': [[0, 1, 0, 0]]}
    """
    if valid.dtype != torch.bool:
        raise ShapeError(f"valid: expected a bool tensor, got {valid.dtype}")
    for name, mask in (("occlusion", occlusion), ("border", border), ("obj_map", obj_map)):
        if mask is not None and mask.shape != valid.shape:
            raise ShapeError(f"{name}: shape {tuple(mask.shape)} differs from valid {tuple(valid.shape)}")
    regions = {"all": valid}
    if occlusion is not None:
        regions["noc"] = valid & ~occlusion.bool()
        regions["occ"] = valid & occlusion.bool()
    if border is not None:
        regions["border"] = valid & border.bool()
    if obj_map is not None:
        fg = obj_map > 0
        regions["fg"], regions["bg"] = valid & fg, valid & ~fg
        if occlusion is not None:
            regions["noc_fg"], regions["noc_bg"] = regions["noc"] & fg, regions["noc"] & ~fg
    return {name: regions[name] for name in REGIONS if name in regions}


def normal_angles(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Angle between predicted and ground-truth normals, degrees, per pixel.

    Args:
        pred: (3, H, W) normals (normalised here; a zero vector gives 90°).
        target: (3, H, W) unit normals.

    Returns:
        (H, W) float64 degrees in [0, 180].

    Example:
        >>> p = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]).view(3, 1, 2)
        >>> normal_angles(p, torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 1, 2)).round().tolist()
        [[45.0, 45.0]]
    """
    if pred.dim() != 3 or pred.shape[0] != 3 or pred.shape != target.shape:
        raise ShapeError(f"normals: expected two (3, H, W) maps, got {tuple(pred.shape)} and {tuple(target.shape)}")
    p, t = pred.double(), target.double()
    p = p / torch.linalg.vector_norm(p, dim=0, keepdim=True).clamp_min(1e-12)
    t = t / torch.linalg.vector_norm(t, dim=0, keepdim=True).clamp_min(1e-12)
    return torch.rad2deg(torch.acos((p * t).sum(0).clamp(-1.0, 1.0)))


def angle_histogram(angles: torch.Tensor) -> np.ndarray:
    """(N,) degrees → (:data:`ANGLE_BINS`,) int64 counts of :data:`ANGLE_BIN_DEG`-wide bins."""
    index = torch.floor(angles.double() / ANGLE_BIN_DEG).clamp(0, ANGLE_BINS - 1).long()
    return torch.bincount(index.view(-1), minlength=ANGLE_BINS).numpy().astype(np.int64)


def histogram_median(hist: np.ndarray) -> float | None:
    """The median of the values a histogram counts (bin centres; even counts average the middle two)."""
    n = int(hist.sum())
    if n == 0:
        return None
    cum = np.cumsum(hist)
    centre = lambda rank: (int(np.searchsorted(cum, rank, side="right")) + 0.5) * ANGLE_BIN_DEG
    return 0.5 * (centre((n - 1) // 2) + centre(n // 2))


def image_sums(
    pred: torch.Tensor,
    target: torch.Tensor,
    regions: dict[str, torch.Tensor],
    pred_normals: torch.Tensor | None = None,
    gt_normals: torch.Tensor | None = None,
    normal_valid: torch.Tensor | None = None,
) -> dict[str, dict[str, Any]]:
    """One image's per-region sums, to be added with :class:`RegionAccumulator`.

    Args:
        pred, target: (1, H, W) or (H, W) disparity, pixels.
        regions: ``{name: mask}`` from :func:`region_masks`, same shape.
        pred_normals, gt_normals: (3, H, W) disparity-space normals, or None (no normal metrics).
        normal_valid: (1, H, W) or (H, W) bool, where ``gt_normals`` is ground truth.

    Returns:
        ``{region: sums}``: ``count``, ``abs_err_sum`` (px), ``sq_err_sum`` (px²), ``bad1`` … ``bad4``,
        ``d1`` (counts); with normals also ``normal_count``, ``normal_sum`` (degrees) and
        ``normal_hist`` (int64 histogram of angles, :func:`angle_histogram`).

    Example:
        >>> s = image_sums(torch.tensor([[2.0, 9.0]]), torch.tensor([[1.0, 1.0]]), {"all": torch.tensor([[True, True]])})
        >>> s["all"]["count"], s["all"]["abs_err_sum"], s["all"]["bad4"], s["all"]["d1"]
        (2, 9.0, 1, 1)
    """
    p, t = _plane("pred", pred), _plane("target", target)
    _same_size(pred=p, target=t)
    names = list(regions)
    masks = [_plane(name, regions[name]) for name in names]
    _same_size(pred=p, **dict(zip(names, masks)))
    if not names:
        return {}
    # Δ in the inputs' precision (at least float32), as ninet.metrics.disparity_errors
    dtype = torch.promote_types(torch.promote_types(p.dtype, t.dtype), torch.float32)
    union = torch.stack(masks).any(0)
    err = torch.where(union, (p.to(dtype) - t.to(dtype)).abs(), torch.zeros((), dtype=dtype))
    # one (pixels, statistics) matrix, summed per region by one product: counts stay exact in float64
    stats = [torch.ones_like(err, dtype=torch.float64), err.double(), err.double().square()]
    stats += [(err > tau).double() for tau in BAD_THRESHOLDS.values()]
    stats.append(d1_outliers(p, t, union).double())
    keys = ["count", "abs_err_sum", "sq_err_sum", *BAD_THRESHOLDS, "d1"]
    table = (torch.stack(masks).view(len(names), -1).double() @ torch.stack(stats, -1).view(-1, len(stats))).tolist()
    angles = nvalid = None
    if pred_normals is not None and gt_normals is not None:
        angles = normal_angles(pred_normals, gt_normals)
        nvalid = (
            _plane("normal_valid", normal_valid) if normal_valid is not None else torch.ones_like(t, dtype=torch.bool)
        )
        _same_size(pred=p, normals=angles, normal_valid=nvalid)
    out: dict[str, dict[str, Any]] = {}
    for name, mask, values in zip(names, masks, table):
        sums: dict[str, Any] = {
            key: (value if key in ("abs_err_sum", "sq_err_sum") else round(value)) for key, value in zip(keys, values)
        }
        if angles is not None:
            chosen = angles[mask & nvalid]
            sums["normal_count"] = int(chosen.numel())
            sums["normal_sum"] = float(chosen.sum())
            sums["normal_hist"] = angle_histogram(chosen)
        out[name] = sums
    return out


def finalize(sums: dict[str, Any]) -> dict[str, float | int | None]:
    """One region's sums → its metrics (:data:`METRICS`); None (never NaN) where nothing was counted.

    Example:
        >>> m = finalize({"count": 2, "abs_err_sum": 3.0, "sq_err_sum": 5.0, "bad1": 1, "bad2": 0, "bad3": 0, "bad4": 0, "d1": 0})
        >>> m["epe"], m["avgerr"], round(m["rmse"], 4), m["bad1"], m["pixels"]
        (1.5, 1.5, 1.5811, 50.0, 2)
    """
    n = int(sums.get("count", 0))
    out: dict[str, float | int | None] = {}
    if n:
        out["epe"] = out["avgerr"] = sums["abs_err_sum"] / n
        out["rmse"] = math.sqrt(sums["sq_err_sum"] / n)
        for key in (*BAD_THRESHOLDS, "d1"):
            out[key] = 100.0 * sums[key] / n
    else:
        out.update({key: None for key in ("epe", "avgerr", "rmse", *BAD_THRESHOLDS, "d1")})
    out["pixels"] = n
    if "normal_count" in sums:
        nn = int(sums["normal_count"])
        out["normal_mean"] = sums["normal_sum"] / nn if nn else None
        out["normal_median"] = histogram_median(sums["normal_hist"]) if nn else None
        out["normal_pixels"] = nn
    return out


class RegionAccumulator:
    """Adds :func:`image_sums` over images; :meth:`compute` gives the dataset's metrics per region.

    Example:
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
        """``{region: finalize(sums)}`` in :data:`REGIONS` order."""
        order = [r for r in REGIONS if r in self.totals] + [r for r in self.totals if r not in REGIONS]
        return {region: finalize(self.totals[region]) for region in order}
