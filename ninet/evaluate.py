"""Evaluate a network checkpoint or OpenCV SGBM on a dataset spec: the benchmark numbers of §13.

:func:`evaluate` runs one method over every image of a spec's evaluation split and returns an
:class:`EvalReport` with the dataset totals per region (:mod:`ninet.eval_metrics`: pixel-weighted,
exact over the union of the images) and one row per image.

Decisions, stated once:

- **Splits.** ``split=None`` takes each spec's natural evaluation split (:data:`NATURAL_SPLITS`):
  Scene Flow ``test`` (FlyingThings3D TEST), KITTI ``val`` (the reproducible 300/94-style split of
  the training frames, so a model fine-tuned on ``train`` is not scored on its own data),
  synthetic scenes ``val`` (the held-out seed range), everything else ``all``. A split written in
  the spec (``kitti2015:/k15@training``) wins over the argument, as everywhere.
- **Occluded pixels** (regions ``noc``/``occ``), first source that applies, named per image in
  ``ImageRow.occlusion`` and counted in ``EvalReport.occlusion_sources``: the dataset's occlusion
  mask (``dataset``: Scene Flow / folder ``occlusion*/`` maps, synthetic scenes, Middlebury 2014
  ``mask0nocc``, Middlebury v2 ``all`` minus ``nonocc``); KITTI's ``disp_noc`` ground truth
  (``kitti-noc``: occluded = in ``disp_occ`` but not in ``disp_noc``; with a ``@noc`` spec every
  evaluated pixel is non-occluded); a left-right check of the ground truth
  (:func:`ninet.eval_metrics.lr_occlusion`) against the right view's ground truth where the dataset
  ships one (``lr-right-gt``: Scene Flow ``disparity/…/right``, Middlebury ``disp6``/``disp1``), or
  against the left ground truth warped into the right view where that ground truth is dense
  (≥ :data:`DENSE_GT_FRACTION` of the pixels: ``lr-left-gt``); otherwise ``none`` (no ``noc``/``occ``
  for that image: sparse KITTI ground truth without ``disp_noc``).
- **Bordered pixels** (region ``border``): Middlebury's ``disc.png`` where the scene has one
  (``disc-mask``), else within ``border_px`` (default 2) pixels of a ground-truth jump of more than
  1 px between 4-neighbours (``gt-jumps``).
- **Totals** of a region add up the images that have it: with ``noc``/``occ`` known for some images
  only, ``all`` counts every image and ``noc``/``occ`` those with an occlusion source.
- **Evaluated pixels**: valid ground truth, inside Middlebury v2's ``all.png`` where present, and
  below ``max_disp`` when it is given (``max_disp=192`` is the usual Scene Flow protocol, and what
  ``ninet train`` validates with); ``max_disp=None`` keeps every ground-truth pixel, as the KITTI
  and Middlebury benchmarks do.
- **SGBM** (:func:`ninet.classical.sgbm_disparity`, search range ``max_disp``, else the scene's
  Middlebury ``ndisp``, else 192, rounded up to a multiple of 16 and kept below the image width as
  OpenCV requires) leaves holes; they are filled with
  :func:`ninet.classical.fill_holes` (the devkit's background interpolation) so every pixel has an
  estimate and the numbers compare with a dense network's. The raw density (share of pixels SGBM
  itself estimated) is reported per image and in total.
- **Normals**: where the sample has normal ground truth, the angular error of the network's
  normals, or of the normals of the predicted disparity (:func:`ninet.data.normals.normals_from_disparity`,
  the operator the ground truth of real datasets comes from) for SGBM and models without a normal
  branch; ``EvalReport.normal_source`` says which.
"""

from __future__ import annotations

import csv
import importlib
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ninet.errors import CheckpointError, ConfigError, DataError
from ninet.eval_metrics import (
    BORDER_PX,
    METRICS,
    REGIONS,
    RegionAccumulator,
    disparity_discontinuities,
    finalize,
    image_sums,
    lr_occlusion,
    region_masks,
)

METHODS = ("network", "sgbm")
PRECISIONS = ("fp32", "bf16", "fp16", "auto")
#: the split each dataset kind is evaluated on when none is given
NATURAL_SPLITS = {"sceneflow": "test", "kitti2012": "val", "kitti2015": "val", "kitti": "val", "synth": "val"}
DEFAULT_SPLIT = "all"
#: a left ground truth this dense (share of pixels valid) supports the warp-based occlusion check
DENSE_GT_FRACTION = 0.9
#: SGBM's search range when neither ``max_disp`` nor the scene's ``ndisp`` says otherwise
SGBM_DEFAULT_MAX_DISP = 192


@dataclass
class ImageRow:
    """One evaluated image.

    Attributes:
        name: the dataset's name of the pair; ``dataset`` and ``split`` where it comes from.
        left: path of the left image.
        height, width: pixels.
        metrics: ``{region: {metric: value}}`` of this image alone (:func:`ninet.eval_metrics.finalize`).
        seconds: time of the method on this pair (network forward or SGBM), excluding data loading.
        occlusion: the occlusion source (see the module docstring); ``border`` the border source.
        density: raw SGBM density (share of pixels with an SGBM estimate), None for the network.
    """

    name: str
    dataset: str
    split: str
    left: str
    height: int
    width: int
    metrics: dict[str, dict[str, Any]]
    seconds: float
    occlusion: str
    border: str
    density: float | None = None

    @property
    def size(self) -> tuple[int, int]:
        return self.height, self.width

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "dataset": self.dataset, "split": self.split, "left": self.left,
            "height": self.height, "width": self.width, "seconds": self.seconds, "occlusion": self.occlusion,
            "border": self.border, "sgbm_density": self.density, **self.metrics.get("all", {}), "regions": self.metrics,
        }  # fmt: skip


@dataclass
class EvalReport:
    """What :func:`evaluate` measured.

    Attributes:
        spec: the dataset spec; ``splits``: the split each of its parts was evaluated on.
        method: ``"network"`` or ``"sgbm"``; ``checkpoint``: description of the model (None for SGBM).
        totals: ``{region: {metric: value}}`` over every evaluated image (regions with pixels only).
        rows: one :class:`ImageRow` per evaluated image, in dataset order.
        skipped: pairs left out, with the reason (no ground truth).
        normal_source: ``"network"``, ``"disparity"`` (normals of the predicted disparity) or None
            (no normal ground truth).
        density: raw SGBM density over every evaluated image (pixel-weighted), None for the network.
    """

    spec: str
    method: str
    checkpoint: str | None
    splits: dict[str, str]
    totals: dict[str, dict[str, Any]]
    rows: list[ImageRow]
    max_disp: int | None = None
    border_px: int = BORDER_PX
    precision: str | None = None
    device: str = "cpu"
    normal_source: str | None = None
    density: float | None = None
    skipped: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def epe(self) -> float | None:
        return self.totals.get("all", {}).get("epe")

    @property
    def occlusion_sources(self) -> dict[str, int]:
        """``{source: images}``: which occlusion source each image used."""
        return dict(Counter(row.occlusion for row in self.rows))

    @property
    def border_sources(self) -> dict[str, int]:
        return dict(Counter(row.border for row in self.rows))

    def to_json(self) -> dict[str, Any]:
        """The report as one JSON-serialisable object: the ``all`` metrics at the top level
        (``epe``, ``d1``, …), ``noc_epe``/``occ_epe``/``border_epe``, every region under ``regions``,
        one object per image under ``rows``. Missing numbers are null, never NaN."""
        region_epe = {f"{r}_epe": self.totals[r]["epe"] for r in REGIONS if r in self.totals and r != "all"}
        return {
            "spec": self.spec,
            "method": self.method,
            "checkpoint": self.checkpoint,
            "splits": self.splits,
            "images": len(self.rows),
            **self.totals.get("all", finalize({})),
            **region_epe,
            "regions": self.totals,
            "occlusion_sources": self.occlusion_sources,
            "border_sources": self.border_sources,
            "border_px": self.border_px,
            "normal_source": self.normal_source,
            "sgbm_density": self.density,
            "max_disp": self.max_disp,
            "precision": self.precision,
            "device": self.device,
            "seconds": self.seconds,
            "skipped": self.skipped,
            "rows": [row.to_json() for row in self.rows],
        }

    def csv_columns(self) -> list[str]:
        """The CSV header: image columns, then ``metric`` for region ``all`` and ``region_metric`` for the others."""
        regions = [r for r in REGIONS if any(r in row.metrics for row in self.rows)]
        metrics = [m for m in METRICS if any(m in row.metrics.get(r, {}) for row in self.rows for r in regions)]
        head = ["dataset", "split", "name", "left", "height", "width", "seconds", "occlusion", "border", "sgbm_density"]
        return head + [m if r == "all" else f"{r}_{m}" for r in regions for m in metrics]

    def write_csv(self, path: str | Path) -> Path:
        """One row per image (:meth:`csv_columns`); empty cells where a region or metric does not apply."""
        path = Path(path)
        columns = self.csv_columns()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "w", newline="") as handle:
                writer = csv.writer(handle)
                writer.writerow(columns)
                for row in self.rows:
                    cells = {
                        "dataset": row.dataset, "split": row.split, "name": row.name, "left": row.left, "height": row.height,
                        "width": row.width, "seconds": row.seconds, "occlusion": row.occlusion, "border": row.border,
                        "sgbm_density": row.density,
                    }  # fmt: skip
                    for region, values in row.metrics.items():
                        for metric, value in values.items():
                            cells[metric if region == "all" else f"{region}_{metric}"] = value
                    writer.writerow([_cell(cells.get(c)) for c in columns])
        except OSError as exc:
            raise DataError(f"{path}: cannot write the CSV ({exc.strerror or exc})") from None
        return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


# -- data ---------------------------------------------------------------------------------------


def _open(spec: str, split: str | None) -> tuple[Any, dict[str, str]]:
    """The dataset of ``spec`` (each part on its natural split unless told) and the splits used."""
    from ninet.data.spec import StereoConcat, open_spec, parse_specs

    parts, splits = [], {}
    for part in parse_specs(spec):
        chosen = part.split or split or NATURAL_SPLITS.get(part.kind, DEFAULT_SPLIT)
        dataset = open_spec(part, chosen)
        if len(dataset) == 0:
            raise DataError(
                f"dataset spec '{part.text}': no pairs in split '{chosen}' (choose another with --split or @SPLIT)"
            )
        parts.append(dataset)
        splits[part.text] = chosen
    return (parts[0] if len(parts) == 1 else StereoConcat(parts, spec)), splits


def _kitti_occlusion(sample) -> torch.Tensor | None:
    """Occluded = in ``disp_occ`` but not in ``disp_noc``; None when this is not KITTI or no noc file exists."""
    from ninet import io
    from ninet.data.kitti import LAYOUTS

    meta = sample.meta
    year, gt, disparity = meta.get("year"), meta.get("gt"), meta.get("disparity")
    if year not in LAYOUTS or disparity is None:
        return None
    if gt == "noc":
        return torch.zeros_like(sample.valid)
    noc = Path(disparity).parent.parent / LAYOUTS[year]["noc"] / Path(disparity).name
    if not noc.exists():
        return None
    _, noc_valid = io.read_kitti_disparity(noc)
    if noc_valid.shape != tuple(sample.valid.shape[-2:]):
        raise DataError(f"{noc}: size {noc_valid.shape[1]}×{noc_valid.shape[0]} differs from {disparity}")
    return sample.valid & ~torch.from_numpy(noc_valid).view_as(sample.valid)


#: Middlebury 2001/2003 left ground truth → the right view's
_RIGHT_GT_STEMS = {"disp2": "disp6", "disp0": "disp1"}


def _right_ground_truth(sample) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The right view's ground truth where the dataset ships it (Scene Flow/folder ``…/right/``,
    Middlebury 2001/2003 ``disp6``/``disp1``), else None."""
    from ninet import io

    disparity = sample.meta.get("disparity")
    if disparity is None:
        return None
    path = Path(disparity)
    candidates: list[Path] = []
    scale = sample.meta.get("scale")
    if scale is not None and path.stem in _RIGHT_GT_STEMS:
        stem = _RIGHT_GT_STEMS[path.stem]
        candidates = [path.with_name(stem + ext) for ext in (path.suffix, ".pgm", ".png")]
    elif scale is None and path.parent.name == "left" and "year" not in sample.meta:
        candidates = [path.parent.parent / "right" / path.name]
    found = next((p for p in candidates if p.exists()), None)
    if found is None:
        return None
    if scale is not None:
        right, valid = io.read_scaled_disparity(found, float(scale))
    else:
        right, valid = io.read_disparity(found)
        valid = valid & np.isfinite(right) & (right > 0)
    if right.shape != tuple(sample.valid.shape[-2:]):
        return None
    return torch.from_numpy(np.ascontiguousarray(right, dtype=np.float32))[None], torch.from_numpy(valid)[None]


def _occlusion(sample) -> tuple[torch.Tensor | None, str]:
    """The occlusion mask of a sample and its source (module docstring, "Occluded pixels")."""
    if sample.has_occlusion:
        return sample.occlusion, "dataset"
    kitti = _kitti_occlusion(sample)
    if kitti is not None:
        return kitti, "kitti-noc"
    right = _right_ground_truth(sample)
    if right is not None:
        return lr_occlusion(sample.disparity, sample.valid, *right), "lr-right-gt"
    if sample.valid.float().mean() >= DENSE_GT_FRACTION:
        return lr_occlusion(sample.disparity, sample.valid), "lr-left-gt"
    return None, "none"


# -- methods ------------------------------------------------------------------------------------


def _default_checkpoint() -> Path:
    """``ninet.inference.default_checkpoint()`` where that exists, else a CheckpointError asking for one."""
    missing = CheckpointError(
        "no checkpoint given and no bundled default model in this install: pass --checkpoint PATH (a .safetensors file written by ninet train)"
    )
    try:
        module = importlib.import_module("ninet.inference")
    except ModuleNotFoundError as exc:
        if exc.name not in ("ninet.inference",):
            raise
        raise missing from None
    finder = getattr(module, "default_checkpoint", None)
    path = finder() if callable(finder) else None
    if path is None:
        raise missing
    return Path(path)


class _Network:
    def __init__(self, checkpoint: str | Path | None, precision: str, device: str):
        from ninet.checkpoint import load_checkpoint
        from ninet.train.precision import autocast, memory_format, resolve_device, resolve_precision

        self.device = resolve_device(device)
        self.precision = resolve_precision(precision, self.device)
        path = Path(checkpoint) if checkpoint is not None else _default_checkpoint()
        self.model, meta = load_checkpoint(path, device=self.device)
        self.autocast = lambda: autocast(self.precision, self.device)
        self.memory_format = memory_format(self.precision, self.device)
        self.model = self.model.to(memory_format=self.memory_format)
        width = meta.get("config", {}).get("width")
        self.description = (
            f"{path} (variant {meta.get('variant', '?')}" + (f", width {width}" if width is not None else "") + ")"
        )

    def __call__(self, sample, max_disp: int | None) -> tuple[torch.Tensor, torch.Tensor | None, float | None]:
        left = sample.left[None].to(self.device).contiguous(memory_format=self.memory_format)
        right = sample.right[None].to(self.device).contiguous(memory_format=self.memory_format)
        with torch.inference_mode(), self.autocast():
            out = self.model(left, right)
        normals = out.normals[0].float().cpu() if out.normals is not None else None
        return out.disparity[0].float().cpu(), normals, None

    def synchronize(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)


class _SGBM:
    description = None
    precision = None

    def __call__(self, sample, max_disp: int | None) -> tuple[torch.Tensor, torch.Tensor | None, float | None]:
        from ninet.classical import fill_holes, sgbm_disparity

        to_u8 = lambda image: (image.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
        search = 16 * math.ceil((max_disp or sample.meta.get("ndisp") or SGBM_DEFAULT_MAX_DISP) / 16)
        width = sample.left.shape[-1]
        search = min(search, 16 * ((width - 1) // 16))  # OpenCV needs numDisparities < the image width
        if search < 16:
            raise DataError(f"{sample.meta.get('left')}: {width} px wide, too narrow for SGBM (at least 17 px)")
        raw, valid = sgbm_disparity(to_u8(sample.left), to_u8(sample.right), search)
        dense = fill_holes(raw, valid)
        return torch.from_numpy(dense)[None], None, float(valid.mean())

    def synchronize(self) -> None:
        pass


# -- the evaluation -----------------------------------------------------------------------------


def evaluate(
    spec: str,
    checkpoint: str | Path | None = None,
    method: str = "network",
    split: str | None = None,
    max_disp: int | None = None,
    precision: str = "fp32",
    device: str = "cpu",
    limit: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    border_px: int = BORDER_PX,
) -> EvalReport:
    """Run ``method`` on every pair of ``spec``'s evaluation split and measure it (§13).

    Args:
        spec: a dataset spec string (:mod:`ninet.data.spec`), several joined by commas.
        checkpoint: a ``.safetensors`` checkpoint for ``method="network"``; None takes
            ``ninet.inference.default_checkpoint()`` where this install has one.
        method: ``"network"`` or ``"sgbm"`` (OpenCV semi-global matching, holes filled).
        split: the split of every part of ``spec``; None: each part's :data:`NATURAL_SPLITS` entry.
        max_disp: evaluate only ground truth below this many pixels, and SGBM's search range;
            None: every ground-truth pixel (SGBM searches the scene's ``ndisp`` or 192 px).
        precision: ``"fp32"``, ``"bf16"``, ``"fp16"`` (CUDA) or ``"auto"`` (the network's autocast).
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        limit: evaluate at most this many pairs (the first ones, in dataset order).
        progress: called as ``progress(done, total)`` before the first pair and after each.
        border_px: radius of the ``border`` region around ground-truth discontinuities, pixels.

    Returns:
        An :class:`EvalReport`: totals per region and one row per evaluated image.

    Raises:
        DataError: unknown spec, missing folder, empty split, unreadable files, left and right
            views of different sizes, no pair with ground truth.
        CheckpointError: no checkpoint (and no bundled default), or one the loader rejects.
        ConfigError: unknown method or precision, bad ``limit``/``max_disp``/``border_px``, no CUDA.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown method '{method}'; known methods: {', '.join(METHODS)}")
    if precision not in PRECISIONS:
        raise ConfigError(f"unknown precision '{precision}'; choose {', '.join(PRECISIONS)}")
    if limit is not None and limit < 1:
        raise ConfigError(f"limit must be ≥ 1, got {limit}")
    if max_disp is not None and not max_disp > 0:
        raise ConfigError(f"max_disp must be a positive number of pixels, got {max_disp}")
    if border_px < 0:
        raise ConfigError(f"border_px must be ≥ 0, got {border_px}")
    started = time.perf_counter()
    dataset, splits = _open(spec, split)
    runner = _Network(checkpoint, precision, device) if method == "network" else _SGBM()
    total = len(dataset) if limit is None else min(limit, len(dataset))
    accumulator = RegionAccumulator()
    rows: list[ImageRow] = []
    skipped: list[str] = []
    normal_sources: set[str] = set()
    density_pixels = density_total = 0.0
    if progress is not None:
        progress(0, total)
    for index in range(total):
        sample = dataset[index]
        name = sample.meta.get("name") or str(index)
        if sample.left.shape != sample.right.shape:
            raise DataError(
                f"{sample.meta.get('right')}: size {tuple(sample.right.shape[-2:])} differs from the left view {sample.meta.get('left')} {tuple(sample.left.shape[-2:])}"
            )
        evaluated = sample.valid.clone()
        if "all" in sample.masks:  # Middlebury v2: the benchmark's evaluated area
            evaluated &= sample.masks["all"]
        if max_disp is not None:
            evaluated &= sample.disparity < max_disp
        if not evaluated.any():
            skipped.append(
                f"{name}: no ground truth"
                + (f" below max_disp {max_disp}" if max_disp is not None and sample.valid.any() else "")
            )
            if progress is not None:
                progress(index + 1, total)
            continue
        runner.synchronize()
        tick = time.perf_counter()
        pred, pred_normals, density = runner(sample, max_disp)
        runner.synchronize()
        seconds = time.perf_counter() - tick
        if pred.shape != sample.disparity.shape:
            raise DataError(
                f"{name}: the {method} returned a {tuple(pred.shape)} disparity for a {tuple(sample.disparity.shape)} image"
            )
        occlusion, occlusion_source = _occlusion(sample)
        if "disc" in sample.masks:
            border, border_source = sample.masks["disc"], "disc-mask"
        else:
            border, border_source = disparity_discontinuities(sample.disparity, sample.valid, border_px), "gt-jumps"
        regions = region_masks(evaluated, occlusion, border, sample.masks.get("obj_map"))
        normal_args: dict[str, Any] = {}
        if bool(sample.normal_valid.any()):
            normal_valid = sample.normal_valid
            if pred_normals is None:
                from ninet.data.normals import normals_from_disparity

                pred_normals, own_valid = normals_from_disparity(pred[None])
                pred_normals, normal_valid = pred_normals[0], normal_valid & own_valid[0]
                normal_sources.add("disparity")
            else:
                normal_sources.add("network")
            normal_args = {"pred_normals": pred_normals, "gt_normals": sample.normals, "normal_valid": normal_valid}
        sums = image_sums(pred, sample.disparity, regions, **normal_args)
        accumulator.add(sums)
        if density is not None:
            pixels = float(sample.valid[0].numel())
            density_pixels += density * pixels
            density_total += pixels
        h, w = sample.size
        rows.append(
            ImageRow(
                name=name,
                dataset=str(sample.meta.get("dataset", "")),
                split=str(sample.meta.get("split", "")),
                left=str(sample.meta.get("left", "")),
                height=h,
                width=w,
                seconds=seconds,
                metrics={region: finalize(values) for region, values in sums.items()},
                occlusion=occlusion_source,
                border=border_source,
                density=density,
            )
        )
        if progress is not None:
            progress(index + 1, total)
    if not rows:
        raise DataError(
            f"dataset spec '{spec}': none of the {total} pairs has ground truth to evaluate against ({'; '.join(skipped[:3])})"
        )
    totals = {region: values for region, values in accumulator.compute().items() if values["pixels"] > 0}
    return EvalReport(
        spec=spec,
        method=method,
        checkpoint=runner.description,
        splits=splits,
        totals=totals,
        rows=rows,
        max_disp=max_disp,
        border_px=border_px,
        precision=runner.precision,
        device=str(getattr(runner, "device", "cpu")),
        normal_source=" + ".join(sorted(normal_sources)) or None,
        density=density_pixels / density_total if density_total else None,
        skipped=skipped,
        seconds=time.perf_counter() - started,
    )
