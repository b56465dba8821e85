"""Teacher jobs: ``ninet pseudo-normals`` (a dense teacher over KITTI, the fused pseudo normals cached;
spec §5, paper §4.2) and ``ninet proxies`` (SGBM proxies for pairs without ground truth, :mod:`ninet.data.proxies`).

The teacher is a predictor (:mod:`ninet.predict`): OpenCV SGBM (holes filled, then a 5×5 median) or a
ninet checkpoint (its full-resolution disparity; fp32 on the CPU unless told otherwise). Its disparity is fused with the
sparse ground truth by :func:`ninet.data.pseudo_normals.fuse_pseudo_normals` and cached where the KITTI
datasets read it (:func:`ninet.data.pseudo_normals.read_pseudo_normals`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

#: SGBM's search range as a teacher, pixels
SGBM_TEACHER_MAX_DISP = 192


def make_teacher(name: str = "sgbm", device: str = "cpu", precision: str = "fp32") -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The dense teacher ``name`` ("sgbm" or a checkpoint path): (H, W, 3) uint8 pair → (H, W) float32 disparity, px.

    Args:
        name: "sgbm" or a ninet checkpoint.
        device, precision: where and how a checkpoint teacher runs (SGBM: only "cpu", "fp32").

    Raises:
        CheckpointError: the checkpoint is missing or rejected.
        ConfigError: an unknown device or precision, or another than cpu/fp32 for SGBM.
    """
    from ninet.errors import ConfigError
    from ninet.predict import NetworkPredictor, SGBMPredictor
    from ninet.runtime import check_precision, resolve_device

    check_precision(precision)
    if name == "sgbm" and (device, precision) != ("cpu", "fp32"):
        raise ConfigError(f"--device {device} --precision {precision}: the sgbm teacher runs OpenCV on the CPU; they are for a checkpoint teacher")
    resolve_device(device)
    if name == "sgbm":
        import cv2

        sgbm = SGBMPredictor(SGBM_TEACHER_MAX_DISP)
        return lambda left, right: cv2.medianBlur(sgbm.predict(left, right).disparity, 5)
    network = NetworkPredictor.from_checkpoint(name, device=device, precision=precision)
    return lambda left, right: network.predict(left, right).disparity


def compute_pseudo_normals(dataset, out_dir: Path, teacher: str = "sgbm", progress: Callable[[], None] | None = None,
                           device: str = "cpu", precision: str = "fp32") -> list[Path]:  # fmt: skip
    """Compute and cache pseudo normals for every KITTI frame with ground truth in ``dataset``.

    Args:
        dataset: a KITTI :class:`ninet.data.base.PairDataset` (its records: ``extra["year"]``).
        out_dir: the cache root; files go to ``out_dir/<year>/<frame>.npz``, the layout the KITTI
            datasets read through ``@normals=out_dir`` (or by default from ``ROOT/pseudo_normals``).
        teacher: "sgbm" or a ninet checkpoint (:func:`make_teacher`).
        progress: called once per frame written.
        device, precision: where and how a checkpoint teacher runs (:func:`make_teacher`).

    Returns:
        The files written.
    """
    from ninet import io
    from ninet.data.base import read_gt_disparity
    from ninet.data.pseudo_normals import fuse_pseudo_normals, write_pseudo_normals

    teach = make_teacher(teacher, device, precision)
    label = teacher if teacher == "sgbm" else f"checkpoint:{teacher}"
    written = []
    for record in dataset.records:
        if record.disparity is None:
            continue
        left, right = io.read_image(record.left), io.read_image(record.right)
        sparse, valid = read_gt_disparity(record)
        fused = fuse_pseudo_normals(teach(left, right), sparse, valid)
        path = out_dir / record.extra["year"] / f"{record.left.stem}.npz"
        write_pseudo_normals(path, fused, label)
        written.append(path)
        if progress:
            progress()
    return written


def sgbm_proxy(left: np.ndarray, right: np.ndarray, max_disp: int) -> tuple[np.ndarray, np.ndarray]:
    """The SGBM proxy of one pair (:mod:`ninet.data.proxies`): SGBM's left disparity where the
    mirrored pair's SGBM agrees within :data:`ninet.models.sgbm.LR_MAX_DIFF_PX`
    (:func:`ninet.models.sgbm.checked_sgbm`).

    Args:
        left, right: (H, W, 3) uint8 RGB, rectified.
        max_disp: SGBM's search range, pixels (:func:`ninet.models.sgbm.search_range` keeps it below
            the width).

    Returns:
        disparity (H, W) float32 pixels (0 where not kept) and its mask (H, W) bool.
    """
    from ninet.models.sgbm import checked_sgbm

    disparity = checked_sgbm(left, right, max_disp)
    keep = np.isfinite(disparity)
    return np.where(keep, disparity, 0).astype(np.float32), keep


def compute_proxies(spec: str, out_dir: Path, max_disp: int = SGBM_TEACHER_MAX_DISP,
                    progress: Callable[[], None] | None = None) -> list[dict]:  # fmt: skip
    """SGBM proxies (:mod:`ninet.data.proxies`) for every pair of ``spec``, written as a proxy folder.

    Args:
        spec: a dataset spec (one or several, comma-joined); every pair is used, with or without ground truth.
        out_dir: the proxy folder: ``<dataset>/<NNNNN>_<name>.png`` per pair and the index.
        max_disp: SGBM's search range, pixels.
        progress: called once per pair done.

    Returns:
        One row per dataset of the spec: ``dataset``, ``pairs``, ``density`` (% of pixels with a proxy),
        and where the pairs have ground truth, the proxies' quality on it: ``coverage`` (% of the
        ground-truth pixels that have a proxy), ``epe`` (px) and ``bad2`` (%) over those pixels.
    """
    import torch

    from ninet.data.proxies import write_index
    from ninet.data.spec import StereoConcat, open_dataset
    from ninet.eval import MetricAccumulator
    from ninet.io import write_kitti_disparity

    dataset = open_dataset(spec, split="all")
    parts = dataset.datasets if isinstance(dataset, StereoConcat) else [dataset]
    pairs, rows = [], []
    for part in parts:
        quality, kept, pixels, gt_pixels, gt_kept = MetricAccumulator(), 0, 0, 0, 0
        for i, record in enumerate(part.records):
            arrays = part.load_arrays(i)
            disparity, mask = sgbm_proxy(arrays["left"], arrays["right"], max_disp)
            name = f"{part.name}/{i:05d}_{''.join(c if c.isalnum() or c in '-_' else '_' for c in record.left.stem)}.png"
            write_kitti_disparity(out_dir / name, disparity, mask)
            pairs.append({"dataset": part.name, "name": record.name or record.left.stem, "left": str(record.left.resolve()),
                          "right": str(record.right.resolve()), "proxy": name, "density": float(mask.mean())})  # fmt: skip
            kept, pixels = kept + int(mask.sum()), pixels + mask.size
            if "disparity" in arrays:
                valid = arrays["valid"]
                gt_pixels, gt_kept = gt_pixels + int(valid.sum()), gt_kept + int((valid & mask).sum())
                as_map = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None, None]  # noqa: E731
                quality.update(as_map(disparity), as_map(arrays["disparity"]), as_map(valid & mask))
            if progress:
                progress()
        row = {"dataset": part.name, "pairs": len(part.records), "density": 100.0 * kept / max(pixels, 1)}
        if gt_pixels:
            metrics = quality.compute()
            row.update(coverage=100.0 * gt_kept / gt_pixels, epe=metrics["epe"], bad2=metrics["bad2"])
        rows.append(row)
    from ninet.models.sgbm import LR_MAX_DIFF_PX

    teacher = {"method": "OpenCV SGBM + left-right check", "max_disp": max_disp, "lr_max_diff_px": LR_MAX_DIFF_PX, "spec": spec}
    write_index(out_dir, {**teacher, "quality": rows}, pairs)
    return rows
