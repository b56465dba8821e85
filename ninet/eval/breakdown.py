"""Where the errors are: a method's disparity errors broken down by ground-truth disparity and by region.

``ninet eval SPEC --breakdown`` (issue 16): the metrics of :mod:`ninet.eval.sums` (the one kernel) over

- **disparity bins** (:data:`DISPARITY_BINS`): ground truth in [0, 8), [8, 16), [16, 32), [32, 64),
  [64, 128) and ≥ 128 px; each row also holds the mean ground truth and the mean prediction of its
  pixels (``gt_mean``, ``pred_mean``, px), so a range or scale error reads off the rows;
- **regions** (:data:`BREAKDOWN_REGIONS`), each ⊆ the evaluated pixels:
  ``all``; ``noc`` / ``occ`` (the sample's occlusion mask, where known); ``edge`` (within
  :data:`EDGE_PX` = 3 px, Chebyshev, of a ground-truth disparity discontinuity:
  :func:`ninet.eval.regions.disparity_discontinuities`); ``low_texture`` (:func:`low_texture`);
  ``left_band`` (:func:`left_band`: columns whose match may fall left of the right image);
  ``frame`` (within :data:`FRAME_PX` px of any image side: padding and filter borders);
  ``rest`` (non-occluded where known, and in none of edge, low_texture, left_band, frame);

plus, for the picture and the scale check, histograms of |error| (:data:`ERROR_EDGES`) and of the ground
truth and predicted disparities (:data:`DISPARITY_EDGES`) over the evaluated pixels, and the
least-squares line pred = a·gt + b over them (a ≠ 1 is a global scale error, b an offset).

:func:`evaluate_breakdown` runs :func:`ninet.eval.run.evaluate` once per method (the network, and
``sgbm`` to compare) through the same predictor protocol, pixels and regions, with a
:class:`BreakdownAccumulator` watching each prediction.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ninet.errors import ConfigError
from ninet.eval.accumulate import RegionAccumulator
from ninet.eval.regions import as_plane, disparity_discontinuities, same_size
from ninet.eval.report import EvalReport
from ninet.eval.sums import finalize, image_sums

#: ground-truth disparity bins, px: (name, lower bound inclusive, upper bound exclusive)
DISPARITY_BINS: tuple[tuple[str, float, float], ...] = (
    ("0-8", 0.0, 8.0), ("8-16", 8.0, 16.0), ("16-32", 16.0, 32.0),
    ("32-64", 32.0, 64.0), ("64-128", 64.0, 128.0), (">128", 128.0, math.inf),
)  # fmt: skip
#: the regions of the breakdown, in report order (module docstring)
BREAKDOWN_REGIONS: tuple[str, ...] = ("all", "noc", "occ", "edge", "low_texture", "left_band", "frame", "rest")
#: ``edge``: within this many pixels (Chebyshev) of a ground-truth jump of more than 1 px
EDGE_PX = 3
#: ``frame``: within this many pixels of the image's top, bottom, left or right side
FRAME_PX = 16
#: :func:`low_texture`: the side of the averaging window, pixels, and the threshold on the mean gradient
TEXTURE_WINDOW = 9
TEXTURE_THRESHOLD = 0.01
#: lower bounds of the |error| histogram bins, px (the last bin is open: ≥ 128 px)
ERROR_EDGES: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0)
#: lower bounds of the disparity histogram bins, px (the last bin is open: ≥ 256 px)
DISPARITY_EDGES: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 192.0, 256.0)
#: the metrics of a breakdown table, in column order (``share``: % of the evaluated pixels)
TABLE_METRICS: tuple[str, ...] = ("share", "epe", "bad2", "d1")


def low_texture(left: torch.Tensor, window: int = TEXTURE_WINDOW, threshold: float = TEXTURE_THRESHOLD) -> torch.Tensor:
    """Pixels of little local texture: the mean Sobel gradient magnitude of the grey image is small.

    grey = 0.299 R + 0.587 G + 0.114 B (in [0, 1]); g = |(Sobel_x, Sobel_y)| / 8 (the Sobel kernels
    divided by 8: on a linear ramp g is the slope, grey units per pixel; borders replicated); low
    texture where the mean of g over a ``window`` × ``window`` square (borders replicated) is below
    ``threshold``. The default 0.01 is 2.55 grey levels (of 255) per pixel.

    Args:
        left: (3, H, W) float RGB in [0, 1].
        window: odd window side, pixels.
        threshold: grey units (of 1) per pixel.

    Returns:
        (1, H, W) bool.

    Example:
        >>> flat, ramp = torch.full((3, 12, 12), 0.5), torch.linspace(0, 1, 12).expand(3, 12, 12)
        >>> bool(low_texture(flat).all()), bool(low_texture(ramp)[0, 6, 6])
        (True, False)
    """
    if left.dim() != 3 or left.shape[0] != 3:
        raise ConfigError(f"left: expected a (3, H, W) RGB image, got {tuple(left.shape)}")
    if window < 1 or window % 2 == 0:
        raise ConfigError(f"window: expected an odd number of pixels, got {window}")
    weights = torch.tensor([0.299, 0.587, 0.114], dtype=torch.float32).view(3, 1, 1)
    grey = (left.float() * weights).sum(0)[None, None]
    sobel_x = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]) / 8.0
    kernels = torch.stack((sobel_x, sobel_x.T))[:, None]
    grad = F.conv2d(F.pad(grey, (1, 1, 1, 1), mode="replicate"), kernels)
    magnitude = grad.square().sum(1, keepdim=True).sqrt()
    r = window // 2
    mean = F.avg_pool2d(F.pad(magnitude, (r, r, r, r), mode="replicate"), window, stride=1)
    return (mean < threshold)[0]


def left_band(disparity: torch.Tensor, evaluated: torch.Tensor) -> torch.Tensor:
    """The columns x < D, D the largest evaluated ground-truth disparity of the image (px, rounded up).

    There a pixel's match x − d may fall left of the right image's first column: the network sees a
    cut cost volume and SGBM a cut search range.

    Args:
        disparity, evaluated: (1, H, W) ground truth (px) and bool mask.

    Returns:
        (1, H, W) bool (every column where nothing is evaluated: all False).
    """
    d, ok = as_plane("disparity", disparity), as_plane("evaluated", evaluated)
    same_size(disparity=d, evaluated=ok)
    width = math.ceil(float(d[ok].max())) if ok.any() else 0
    band = torch.zeros_like(ok)
    band[:, :width] = True
    return band.reshape(disparity.shape)


def frame(shape: Sequence[int], px: int = FRAME_PX) -> torch.Tensor:
    """Pixels within ``px`` pixels of any side of an image of ``shape`` (…, H, W): bool of that shape."""
    h, w = shape[-2:]
    inner = torch.zeros(h, w, dtype=torch.bool)
    inner[px : max(px, h - px), px : max(px, w - px)] = True
    return (~inner).expand(*shape).clone()


def breakdown_masks(
    disparity: torch.Tensor,
    evaluated: torch.Tensor,
    left: torch.Tensor,
    occlusion: torch.Tensor | None = None,
    valid: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The masks of one image: the :data:`DISPARITY_BINS` by name, then the :data:`BREAKDOWN_REGIONS` it has.

    Args:
        disparity: (1, H, W) ground truth, px.
        evaluated: (1, H, W) bool, the pixels evaluated (every mask ⊆ it).
        left: (3, H, W) float RGB in [0, 1] (for ``low_texture``).
        occlusion: (1, H, W) bool, True = occluded; None when unknown (no ``noc``/``occ``).
        valid: (1, H, W) bool, all the ground truth (where discontinuities are looked for); None: ``evaluated``.

    Returns:
        ``{name: (1, H, W) bool}``, bins first.
    """
    valid = evaluated if valid is None else valid
    masks = {name: evaluated & (disparity >= lo) & (disparity < hi) for name, lo, hi in DISPARITY_BINS}
    visible = evaluated if occlusion is None else evaluated & ~occlusion
    regions = {"all": evaluated}
    if occlusion is not None:
        regions["noc"], regions["occ"] = visible, evaluated & occlusion
    regions["edge"] = evaluated & disparity_discontinuities(disparity, valid, border_px=EDGE_PX)
    regions["low_texture"] = evaluated & low_texture(left)
    regions["left_band"] = evaluated & left_band(disparity, evaluated)
    regions["frame"] = evaluated & frame(evaluated.shape)
    regions["rest"] = visible & ~(regions["edge"] | regions["low_texture"] | regions["left_band"] | regions["frame"])
    return {**masks, **regions}


def _histogram(values: torch.Tensor, edges: Sequence[float]) -> np.ndarray:
    """(len(edges),) int64 counts of ``values`` in [edges[i], edges[i + 1]), the last bin open."""
    index = torch.bucketize(values.double(), torch.tensor(edges[1:], dtype=torch.float64), right=True)
    return torch.bincount(index, minlength=len(edges)).numpy().astype(np.int64)


def image_breakdown(
    pred: torch.Tensor, disparity: torch.Tensor, masks: dict[str, torch.Tensor]
) -> dict[str, Any]:
    """One image's breakdown sums, to be added over images (:class:`BreakdownAccumulator`).

    Args:
        pred, disparity: (1, H, W) predicted and ground-truth disparity, px.
        masks: :func:`breakdown_masks` of the image (its ``all`` is the evaluated area).

    Returns:
        ``sums`` (``{row: sums}``: :func:`ninet.eval.sums.image_sums`, with ``gt_sum`` and ``pred_sum``
        in px added to the bins), ``error_hist``, ``gt_hist``, ``pred_hist`` (int64 arrays over
        :data:`ERROR_EDGES` / :data:`DISPARITY_EDGES`), ``fit`` (float64 [n, Σgt, Σpred, Σgt², Σgt·pred]).
    """
    sums = image_sums(pred, disparity, masks)
    gt, p = disparity.double(), pred.double()
    for name, _, _ in DISPARITY_BINS:
        m = masks[name]
        sums[name]["gt_sum"], sums[name]["pred_sum"] = float(gt[m].sum()), float(p[m].sum())
    ok = masks["all"]
    x, y = gt[ok], p[ok]
    return {
        "sums": sums,
        "error_hist": _histogram((y - x).abs(), ERROR_EDGES),
        "gt_hist": _histogram(x, DISPARITY_EDGES),
        "pred_hist": _histogram(y, DISPARITY_EDGES),
        "fit": np.array([x.numel(), x.sum(), y.sum(), x.square().sum(), (x * y).sum()], dtype=np.float64),
    }


def fit_line(fit: np.ndarray) -> dict[str, float | int | None]:
    """Least squares pred = a·gt + b from the sums [n, Σx, Σy, Σx², Σxy]: ``{"a", "b", "pixels"}``.

    ``a`` and ``b`` are None with fewer than two pixels or a constant ground truth.

    Example:
        >>> fit_line(np.array([3.0, 6.0, 14.0, 14.0, 31.0]))  # (1, 3), (2, 5), (3, 6)
        {'a': 1.5, 'b': 1.6666666666666667, 'pixels': 3}
    """
    n, sx, sy, sxx, sxy = (float(v) for v in fit)
    det = n * sxx - sx * sx
    if n < 2 or det <= 1e-12 * max(n * sxx, 1.0):
        return {"a": None, "b": None, "pixels": int(n)}
    a = (n * sxy - sx * sy) / det
    return {"a": a, "b": (sy - a * sx) / n, "pixels": int(n)}


@dataclass
class Example:
    """One image kept for the picture: ``left`` (H, W, 3) uint8, ``gt`` (H, W) px, ``valid`` (H, W) bool,
    ``pred`` ``{method: (H, W) px}``."""

    name: str
    left: np.ndarray
    gt: np.ndarray
    valid: np.ndarray
    pred: dict[str, np.ndarray] = field(default_factory=dict)


class BreakdownAccumulator:
    """Adds :func:`image_breakdown` over the images ``method`` evaluates; keeps the first ``examples`` of them.

    Call it as ``evaluate(..., observe=accumulator)``: ``accumulator(sample, pred, evaluated)``.
    """

    def __init__(self, method: str = "network", examples: int = 2) -> None:
        self.method = method
        self.rows = RegionAccumulator()
        self.hists: dict[str, np.ndarray] = {}
        self.examples: list[Example] = []
        self.keep = examples

    def __call__(self, sample, pred: torch.Tensor, evaluated: torch.Tensor) -> None:
        """Add one evaluated sample (:class:`ninet.data.sample.StereoSample`), its prediction (1, H, W) px
        and the evaluated pixels (1, H, W) bool."""
        occlusion = sample.occlusion if sample.has_occlusion else None
        masks = breakdown_masks(sample.disparity, evaluated, sample.left, occlusion, sample.valid)
        self.add(image_breakdown(pred, sample.disparity, masks))
        if len(self.examples) < self.keep:
            left = (sample.left.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
            name = f"{sample.meta.get('dataset', '')} {sample.meta.get('name', '')}".strip()
            gt, ok = sample.disparity[0].numpy(), evaluated[0].numpy()
            self.examples.append(Example(name, left, gt, ok, {self.method: pred[0].numpy()}))

    def add(self, image: dict[str, Any]) -> None:
        """Add one :func:`image_breakdown`."""
        self.rows.add(image["sums"])
        for key in ("error_hist", "gt_hist", "pred_hist", "fit"):
            self.hists[key] = self.hists[key] + image[key] if key in self.hists else image[key].copy()

    def compute(self) -> dict[str, Any]:
        """The breakdown as a JSON-serialisable object (missing numbers are null, never NaN):

        ``images``; ``bins`` and ``regions`` (``{row: {"share": % of the evaluated pixels, epe, rmse, bad1…4,
        d1, pixels}}``, bins also ``gt_mean``/``pred_mean`` px); ``error_histogram`` (``edges``: lower bounds
        px, ``counts``); ``disparity_histogram`` (``edges``, ``gt``, ``pred``); ``fit`` (:func:`fit_line`);
        the definitions ``edge_px``, ``frame_px``, ``texture`` (window, threshold).
        """
        totals = self.rows.totals
        everything = int(totals.get("all", {}).get("count", 0))

        def row(name: str) -> dict[str, Any]:
            sums = totals[name]
            out = {"share": 100.0 * sums["count"] / everything if everything else None, **finalize(sums)}
            if "gt_sum" in sums:
                out["gt_mean"] = sums["gt_sum"] / sums["count"] if sums["count"] else None
                out["pred_mean"] = sums["pred_sum"] / sums["count"] if sums["count"] else None
            return out

        h = self.hists
        return {
            "images": self.rows.images,
            "bins": {name: row(name) for name, _, _ in DISPARITY_BINS if name in totals},
            "regions": {name: row(name) for name in BREAKDOWN_REGIONS if name in totals},
            "error_histogram": {"edges": list(ERROR_EDGES), "counts": h["error_hist"].tolist() if h else []},
            "disparity_histogram": {
                "edges": list(DISPARITY_EDGES),
                "gt": h["gt_hist"].tolist() if h else [],
                "pred": h["pred_hist"].tolist() if h else [],
            },
            "fit": fit_line(h["fit"]) if h else fit_line(np.zeros(5)),
            "edge_px": EDGE_PX,
            "frame_px": FRAME_PX,
            "texture": {"window": TEXTURE_WINDOW, "threshold": TEXTURE_THRESHOLD},
        }


@dataclass
class BreakdownRun:
    """What :func:`evaluate_breakdown` measured: per method its :class:`EvalReport` and breakdown
    (:meth:`BreakdownAccumulator.compute`), and the example images with every method's prediction."""

    reports: dict[str, EvalReport]
    breakdowns: dict[str, dict[str, Any]]
    examples: list[Example]

    @property
    def report(self) -> EvalReport:
        """The first method's report, its ``breakdown`` set to :meth:`to_json` (every method's breakdown)."""
        return next(iter(self.reports.values()))

    def to_json(self) -> dict[str, Any]:
        """``{method: breakdown}``, each with the method's ``source`` (checkpoint or SGBM) added."""
        return {
            m: {"method": m, "source": self.reports[m].checkpoint or "OpenCV SGBM, holes filled", **b}
            for m, b in self.breakdowns.items()
        }

    def table(
        self, metrics: Sequence[str] = TABLE_METRICS
    ) -> tuple[list[tuple[str, str]], list[tuple[str, list[Any]]]]:
        """Rows = bins then regions, columns = (metric, method) pairs, methods side by side per metric.

        Returns:
            ``(columns, rows)``: columns ``[(metric, method), …]`` (``share`` once, it is the same for
            every method), rows ``[(row label, [value per column]), …]`` (None where a row has no pixels).
        """
        methods = list(self.breakdowns)
        columns = [(m, method) for m in metrics for method in (methods[:1] if m == "share" else methods)]
        first = self.breakdowns[methods[0]]
        rows = []
        for kind, prefix in (("bins", "gt px "), ("regions", "")):
            for name in first[kind]:
                cells = [self.breakdowns[method][kind].get(name, {}).get(metric) for metric, method in columns]
                rows.append((prefix + name, cells))
        return columns, rows

    def picture(self, title: str, examples: int | None = None, **layout: int) -> np.ndarray:
        """The error maps of the (first ``examples``) examples and the bar charts, one (H, W, 3) RGB uint8
        image: :func:`ninet.viz.breakdown.breakdown_picture` (``layout``: its ``width``, ``cell_height``)."""
        from ninet.viz.breakdown import breakdown_picture

        return breakdown_picture(title, self.breakdowns, self.examples[:examples], **layout)

    def write_picture(self, path: str | Path, title: str, **options: Any) -> Path:
        """Write :meth:`picture` (``options``: its ``examples``, ``width``, ``cell_height``) as a PNG.

        Parent folders are created.

        Raises:
            DataError: not a .png path, or it cannot be written.
        """
        from ninet.viz.images import save_png

        return save_png(path, self.picture(title, **options))


def evaluate_breakdown(
    spec: str,
    methods: Sequence[str] = ("network",),
    examples: int = 2,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> BreakdownRun:
    """:func:`ninet.eval.run.evaluate` with the breakdown, once per method on the same pairs.

    Args:
        spec: a dataset spec (:mod:`ninet.data.spec`).
        methods: ``"network"`` and/or ``"sgbm"``, in table order; ``options["checkpoint"]`` and ``["overrides"]`` go to the network only.
        examples: how many of the first images to keep for the picture.
        progress: ``progress(done, total)`` over all the methods' pairs.
        **options: the rest of :func:`~ninet.eval.run.evaluate`'s arguments (``checkpoint``, ``split``,
            ``max_disp``, ``precision``, ``device``, ``limit``, ``border_px``, ``overrides``).

    Returns:
        A :class:`BreakdownRun`.

    Raises:
        ConfigError: no method, or a method twice; and whatever :func:`~ninet.eval.run.evaluate` raises.
    """
    from ninet.eval.run import evaluate

    if not methods or len(set(methods)) != len(methods):
        raise ConfigError(f"--compare: expected distinct methods, got {', '.join(methods) or 'none'}")
    reports, breakdowns, kept = {}, {}, []
    for i, method in enumerate(methods):
        accumulator = BreakdownAccumulator(method, examples)
        step = None
        if progress is not None:
            step = lambda done, total, i=i: progress(i * total + done, len(methods) * total)  # noqa: E731
        opts = {**options, **{k: options.get(k) if method == "network" else None for k in ("checkpoint", "overrides")}}
        reports[method] = evaluate(spec, method=method, progress=step, observe=accumulator, **opts)
        breakdowns[method] = accumulator.compute()
        for j, example in enumerate(accumulator.examples):  # the same pairs, in the same order, for every method
            if i == 0:
                kept.append(example)
            else:
                kept[j].pred.update(example.pred)
    run = BreakdownRun(reports, breakdowns, kept)
    run.report.breakdown = run.to_json()
    return run
