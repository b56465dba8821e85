"""Evaluate a network checkpoint or OpenCV SGBM on a dataset spec: the benchmark numbers of §13.

:func:`evaluate` runs one predictor (:mod:`ninet.predict`) over every image of a spec's evaluation split
and returns an :class:`~ninet.eval.report.EvalReport` with the dataset totals per region
(:mod:`ninet.eval.sums`: pixel-weighted, exact over the union of the images) and one row per image.

Decisions, stated once:

- **Splits.** ``split=None`` takes each spec's natural evaluation split (:data:`NATURAL_SPLITS`):
  Scene Flow ``test`` (FlyingThings3D TEST), KITTI ``val`` (the reproducible 300/94-style split of
  the training frames, so a model fine-tuned on ``train`` is not scored on its own data),
  synthetic scenes ``val`` (the held-out seed range), everything else ``all``. A split written in
  the spec (``kitti2015:/k15@training``) wins over the argument, as everywhere.
- **Occluded pixels** (regions ``noc``/``occ``): the sample's occlusion mask, which the dataset
  derives (:mod:`ninet.data.occlusion`: the dataset's own mask, KITTI's ``disp_noc``, a left-right
  check of the ground truth) and names in :attr:`~ninet.data.sample.StereoSample.occlusion_source`;
  per image in ``ImageRow.occlusion``, counted in ``EvalReport.occlusion_sources``. ``none``: no
  ``noc``/``occ`` for that image (sparse KITTI ground truth without ``disp_noc``).
- **Bordered pixels** (region ``border``): Middlebury's ``disc.png`` where the scene has one
  (``disc-mask``), else within ``border_px`` (default 2) pixels of a ground-truth jump of more than
  1 px between 4-neighbours (``gt-jumps``).
- **Totals** of a region add up the images that have it: with ``noc``/``occ`` known for some images
  only, ``all`` counts every image and ``noc``/``occ`` those with an occlusion source.
- **Evaluated pixels**: valid ground truth, inside Middlebury v2's ``all.png`` where present, and
  below ``max_disp`` when it is given (``max_disp=192`` is the usual Scene Flow protocol, and what
  ``ninet train`` validates with); ``max_disp=None`` keeps every ground-truth pixel, as the KITTI
  and Middlebury benchmarks do.
- **SGBM** (:class:`ninet.predict.sgbm.SGBMPredictor`: search range ``max_disp``, else the scene's
  Middlebury ``ndisp``, else 192, rounded up to a multiple of 16 and kept below the image width as
  OpenCV requires; holes filled with the devkit's background interpolation) has an estimate at
  every pixel, so the numbers compare with a dense network's. The raw density (share of pixels SGBM
  itself estimated) is reported per image and in total.
- **The network** runs on the sample's images as they are (float in [0, 1]), its predictions are not
  cut at ``max_disp``, and ``seconds`` is its forward pass (device synchronised).
- **Normals**: where the sample has normal ground truth, the angular error of the network's
  normals, or of the normals of the predicted disparity (:func:`ninet.disparity_normals.normals_from_disparity`,
  the operator the ground truth of real datasets comes from) for SGBM and models without a normal
  branch; ``EvalReport.normal_source`` says which (``"disparity σ S px"`` where the network's own are its
  disparity's, ``disparity_normal_sigma``). Every image also gets the **spread** of those
  normals (:func:`ninet.eval.angles.normal_spread`, the median angle to their mean direction, on the
  evaluated pixels) and of the ground truth's where there is one: a constant normal map spreads 0°.
- **Confidence**: where the method returns one (the network's confidence head; SGBM's 1 where it matched,
  0 where a hole was filled), whether it ranks the errors (:mod:`ninet.eval.confidence`: bad-2 above and
  below 0.5, sparsification AUC against the oracle's).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from ninet.data.spec import DEFAULT_SPLIT, NATURAL_SPLITS  # the split each dataset kind is evaluated on
from ninet.errors import ConfigError, DataError
from ninet.eval.accumulate import RegionAccumulator
from ninet.eval.angles import normal_spread
from ninet.eval.confidence import ConfidenceAccumulator
from ninet.eval.regions import BORDER_PX, disparity_discontinuities, region_masks
from ninet.eval.report import EvalReport, ImageRow
from ninet.eval.sums import finalize, image_sums

METHODS = ("network", "sgbm")


def _open(spec: str, split: str | None) -> tuple[Any, dict[str, str]]:
    """The dataset of ``spec`` (each part on its natural split unless told, occlusion derived where it
    can be) and the splits used."""
    from ninet.data.base import PairDataset
    from ninet.data.spec import StereoConcat, open_spec, parse_specs

    parts, splits = [], {}
    for part in parse_specs(spec):
        chosen = part.split or split or NATURAL_SPLITS.get(part.kind, DEFAULT_SPLIT)
        dataset = open_spec(part, chosen)
        if len(dataset) == 0:
            raise DataError(
                f"dataset spec '{part.text}': no pairs in split '{chosen}' (choose another with --split or @SPLIT)"
            )
        if isinstance(dataset, PairDataset):
            dataset.derive_occlusion = True
        parts.append(dataset)
        splits[part.text] = chosen
    return (parts[0] if len(parts) == 1 else StereoConcat(parts, spec)), splits


def _predict(predictor, sample, method: str, max_disp: int | None):
    """``(disparity (1, H, W), normals (3, H, W) or None, confidence (1, H, W) or None, raw density or None,
    seconds)`` of one sample."""
    left, right = (image.permute(1, 2, 0).numpy() for image in (sample.left, sample.right))
    scene_range = {} if method != "sgbm" or max_disp is not None else {"max_disp": sample.meta.get("ndisp")}
    try:
        prediction = predictor.predict(left, right, **scene_range)
    except DataError as exc:
        raise DataError(f"{sample.meta.get('left')}: {exc}") from None
    disparity = torch.from_numpy(prediction.disparity)[None]
    normals = torch.from_numpy(prediction.normals).permute(2, 0, 1) if prediction.normals is not None else None
    confidence = torch.from_numpy(prediction.confidence)[None] if prediction.confidence is not None else None
    density = float((prediction.confidence > 0).mean()) if method == "sgbm" else None
    return disparity, normals, confidence, density, prediction.seconds


def _mean_spread(spreads: list[dict[str, float | None]]) -> dict[str, float | None]:
    """``{"pred": …, "gt": …}``: the mean over images of each image's normal spread, None where none has one."""
    mean = lambda values: sum(values) / len(values) if values else None  # noqa: E731
    return {key: mean([s[key] for s in spreads if s[key] is not None]) for key in ("pred", "gt")}


def evaluated_pixels(sample, max_disp: float | None = None):
    """Bool, shaped as ``sample.valid``: where ``sample``'s ground truth is scored: valid, inside Middlebury
    v2's evaluated area (its ``all`` mask) where the set has one, and below ``max_disp`` when given."""
    evaluated = sample.valid.clone()
    if "all" in sample.masks:  # Middlebury v2: the benchmark's evaluated area
        evaluated &= sample.masks["all"]
    if max_disp is not None:
        evaluated &= sample.disparity < max_disp
    return evaluated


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
    observe: Callable[[Any, torch.Tensor, torch.Tensor], None] | None = None,
    overrides: dict[str, Any] | None = None,
) -> EvalReport:
    """Run ``method`` on every pair of ``spec``'s evaluation split and measure it (§13).

    Args:
        spec: a dataset spec string (:mod:`ninet.data.spec`), several joined by commas.
        checkpoint: a ``.safetensors`` checkpoint for ``method="network"``; None takes the bundled
            default model (:func:`ninet.predict.default_checkpoint`) where this install has one.
        method: ``"network"`` or ``"sgbm"`` (OpenCV semi-global matching, holes filled).
        split: the split of every part of ``spec``; None: each part's :data:`NATURAL_SPLITS` entry.
        max_disp: evaluate only ground truth below this many pixels, and SGBM's search range;
            None: every ground-truth pixel (SGBM searches the scene's ``ndisp`` or 192 px).
        precision: ``"fp32"``, ``"bf16"``, ``"fp16"`` (CUDA) or ``"auto"`` (the network's autocast).
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``.
        limit: evaluate at most this many pairs (the first ones, in dataset order).
        progress: called as ``progress(done, total)`` before the first pair and after each.
        border_px: radius of the ``border`` region around ground-truth discontinuities, pixels.
        observe: called as ``observe(sample, pred, evaluated)`` for each evaluated pair: the
            :class:`~ninet.data.sample.StereoSample`, its prediction (1, H, W) px and the evaluated
            pixels (1, H, W) bool (e.g. :class:`ninet.eval.breakdown.BreakdownAccumulator`).
        overrides: network only: config fields that keep the checkpoint's weights (e.g.
            ``{"window_match_steps": "1,1,1,1"}``); the report's checkpoint names them.

    Returns:
        An :class:`~ninet.eval.report.EvalReport`: totals per region and one row per evaluated image.

    Raises:
        DataError: unknown spec, missing folder, empty split, unreadable files, left and right
            views of different sizes, no pair with ground truth.
        CheckpointError: no checkpoint (and no bundled default), or one the loader rejects.
        ConfigError: unknown method, device or precision, a checkpoint with SGBM, bad
            ``limit``/``max_disp``/``border_px``, no CUDA.
    """
    from ninet.predict import open_predictor
    from ninet.runtime import check_precision

    if method not in METHODS:
        raise ConfigError(f"--method {method}: unknown method; known methods: {', '.join(METHODS)}")
    check_precision(precision)
    if method == "sgbm" and checkpoint is not None:
        raise ConfigError(f"--checkpoint {checkpoint}: method sgbm runs OpenCV SGBM, not a checkpoint (use --method network)")
    if method == "sgbm" and overrides:
        raise ConfigError(f"--set {', '.join(overrides)}: method sgbm has no network config (use --method network)")
    if limit is not None and limit < 1:
        raise ConfigError(f"--limit {limit}: must be at least 1")
    if max_disp is not None and not max_disp > 0:
        raise ConfigError(f"--max-disp {max_disp}: must be a positive number of pixels")
    if border_px < 0:
        raise ConfigError(f"--border-px {border_px}: must be at least 0")
    started = time.perf_counter()
    if method == "network":
        predictor = open_predictor("network", checkpoint, device=device, precision=precision, overrides=overrides)
    else:
        from ninet.runtime import resolve_device

        resolve_device(device)  # a bad --device name is an error for SGBM too, though it runs on the CPU
        predictor = open_predictor("sgbm", max_disp=max_disp)
    dataset, splits = _open(spec, split)
    total = len(dataset) if limit is None else min(limit, len(dataset))
    accumulator = RegionAccumulator()
    rows: list[ImageRow] = []
    skipped: list[str] = []
    normal_sources: set[str] = set()
    density_pixels = density_total = 0.0
    confidence_acc = ConfidenceAccumulator()
    spreads: list[dict[str, float | None]] = []
    if progress is not None:
        progress(0, total)
    for index in range(total):
        sample = dataset[index]
        name = sample.meta.get("name") or str(index)
        if sample.left.shape != sample.right.shape:
            (rh, rw), (lh, lw) = sample.right.shape[-2:], sample.left.shape[-2:]
            raise DataError(f"{sample.meta.get('right')}: {rw}×{rh} differs from the left view {sample.meta.get('left')}, {lw}×{lh} (W×H)")
        evaluated = evaluated_pixels(sample, max_disp)
        if not evaluated.any():
            skipped.append(
                f"{name}: no ground truth"
                + (f" below max_disp {max_disp}" if max_disp is not None and sample.valid.any() else "")
            )
            if progress is not None:
                progress(index + 1, total)
            continue
        pred, pred_normals, confidence, density, seconds = _predict(predictor, sample, method, max_disp)
        if pred.shape != sample.disparity.shape:
            raise DataError(
                f"{name}: the {method} returned a {pred.shape[-1]}×{pred.shape[-2]} disparity for a"
                f" {sample.disparity.shape[-1]}×{sample.disparity.shape[-2]} image (W×H)"
            )
        occlusion = sample.occlusion if sample.has_occlusion else None
        if "disc" in sample.masks:
            border, border_source = sample.masks["disc"], "disc-mask"
        else:
            border, border_source = disparity_discontinuities(sample.disparity, sample.valid, border_px), "gt-jumps"
        regions = region_masks(evaluated, occlusion, border, sample.masks.get("obj_map"))
        normal_args: dict[str, Any] = {}
        own_valid = None  # the network's normals: its normal branch's, or its disparity's own after a Gaussian
        normal_source = f"disparity σ {predictor.normal_sigma:g} px" if predictor.normal_sigma else "network"
        if pred_normals is None:  # SGBM, or a model without a normal branch: the normals of its disparity
            from ninet.disparity_normals import normals_from_disparity

            pred_normals, own_valid = normals_from_disparity(pred[None])
            pred_normals, own_valid, normal_source = pred_normals[0], own_valid[0], "disparity"
        has_normal_gt = bool(sample.normal_valid.any())
        if has_normal_gt:
            normal_sources.add(normal_source)
            normal_valid = sample.normal_valid if own_valid is None else sample.normal_valid & own_valid
            normal_args = {"pred_normals": pred_normals, "gt_normals": sample.normals, "normal_valid": normal_valid}
        spread = {
            "pred": normal_spread(pred_normals, evaluated if own_valid is None else evaluated & own_valid),
            "gt": normal_spread(sample.normals, sample.normal_valid & evaluated) if has_normal_gt else None,
        }
        spreads.append(spread)
        image_confidence = confidence_acc.add(confidence, pred, sample.disparity, evaluated) if confidence is not None else None
        sums = image_sums(pred, sample.disparity, regions, **normal_args)
        if observe is not None:
            observe(sample, pred, evaluated)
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
                occlusion=sample.occlusion_source,
                border=border_source,
                density=density,
                confidence=image_confidence,
                normal_spread=spread,
            )
        )
        if progress is not None:
            progress(index + 1, total)
    if not rows:
        raise DataError(
            f"dataset spec '{spec}': none of the {total} pair{'s' if total != 1 else ''} has ground truth to evaluate against ({'; '.join(skipped[:3])})"
        )
    totals = {region: values for region, values in accumulator.compute().items() if values["pixels"] > 0}
    return EvalReport(
        spec=spec,
        method=method,
        checkpoint=predictor.source if method == "network" else None,
        splits=splits,
        totals=totals,
        rows=rows,
        max_disp=max_disp,
        border_px=border_px,
        precision=predictor.precision,
        device=str(predictor.device),
        normal_source=" + ".join(sorted(normal_sources)) or None,
        density=density_pixels / density_total if density_total else None,
        confidence=confidence_acc.compute(),
        normal_spread=_mean_spread(spreads),
        skipped=skipped,
        seconds=time.perf_counter() - started,
    )
