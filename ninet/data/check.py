"""``ninet data check``: what a dataset folder holds and what is wrong with it, as data."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ninet.data.base import PairDataset, read_gt_disparity
from ninet.data.spec import StereoConcat, open_dataset
from ninet.errors import NinetError


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image: from the PNG header when it is a PNG, else by decoding it."""
    with open(path, "rb") as handle:
        head = handle.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR" and len(head) == 24:
        return struct.unpack(">II", head[16:24])
    from ninet import io

    image = io.read_image(path)
    return image.shape[1], image.shape[0]


def _coverage(with_disparity: int, pairs: int) -> str:
    """How much of a set has ground truth: "every pair", "some pairs" or "no ground truth" (unlabelled)."""
    return "no ground truth" if with_disparity == 0 else "every pair" if with_disparity == pairs else "some pairs"


def _check_pairs(dataset: PairDataset, max_samples: int, progress: Callable[[], None] | None) -> dict[str, Any]:
    sizes: dict[str, int] = {}
    problems = list(dataset.problems)
    with_disparity = sum(r.disparity is not None for r in dataset.records)
    for record in dataset.records:
        try:
            lw, lh = image_size(record.left)
            rw, rh = image_size(record.right)
        except (NinetError, OSError) as exc:
            problems.append(str(exc))
            continue
        if (lw, lh) != (rw, rh):
            problems.append(f"{record.right}: {rw}×{rh}, but the left view {record.left} is {lw}×{lh}")
        sizes[f"{lw}x{lh}"] = sizes.get(f"{lw}x{lh}", 0) + 1
        if progress:
            progress()
    with_gt = [r for r in dataset.records if r.disparity is not None]
    picked = [with_gt[i] for i in np.linspace(0, len(with_gt) - 1, min(max_samples, len(with_gt))).round().astype(int)] if with_gt else []
    lows, highs, densities = [], [], []
    for record in picked:
        try:
            disparity, valid = read_gt_disparity(record)
        except NinetError as exc:
            problems.append(str(exc))
            continue
        densities.append(float(valid.mean()))
        if valid.any():
            lows.append(float(disparity[valid].min()))
            highs.append(float(disparity[valid].max()))
    return {
        "pairs": len(dataset.records),
        "splits": dataset.splits(),
        "with_disparity": with_disparity,
        "ground_truth": _coverage(with_disparity, len(dataset.records)),
        "sizes": sizes,
        "disparity": {
            "sampled": len(densities),
            "min": min(lows) if lows else None,
            "max": max(highs) if highs else None,
            "density": float(np.mean(densities)) if densities else None,
        },
        "problems": problems,
    }


def _check_synthetic(dataset, max_samples: int) -> dict[str, Any]:
    n = min(max_samples, 4, len(dataset))
    arrays = [dataset.load_arrays(i) for i in range(n)]
    h, w = dataset.config.height, dataset.config.width
    return {
        "pairs": len(dataset),
        "splits": dataset.splits(),
        "with_disparity": len(dataset),
        "ground_truth": _coverage(len(dataset), len(dataset)),
        "sizes": {f"{w}x{h}": len(dataset)},
        "disparity": {
            "sampled": n,
            "min": float(min(a["disparity"].min() for a in arrays)) if arrays else None,
            "max": float(max(a["disparity"].max() for a in arrays)) if arrays else None,
            "density": 1.0,
        },
        "problems": [],
    }


def check_dataset(spec: str, split: str = "all", max_samples: int = 100, progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """Validate the dataset(s) a spec names.

    Args:
        spec: a dataset spec string (:mod:`ninet.data.spec`).
        split: which split to list; "all" covers every split the folder has.
        max_samples: ground-truth files read for the disparity range and density (evenly spaced).
        progress: called once per pair whose images were checked.

    Returns:
        ``{"spec", "pairs", "with_disparity", "problems", "datasets": [{"name", "pairs", "splits",
        "with_disparity", "ground_truth", "sizes", "disparity": {"min", "max", "density", "sampled"},
        "problems"}]}``; ``ground_truth`` is "every pair", "some pairs" or "no ground truth"; the
        disparity range and density are None without ground truth.
    """
    from ninet.data.synth.dataset import SyntheticDataset

    dataset = open_dataset(spec, split=split)
    parts = dataset.datasets if isinstance(dataset, StereoConcat) else [dataset]
    reports = []
    for part in parts:
        report = _check_synthetic(part, max_samples) if isinstance(part, SyntheticDataset) else _check_pairs(part, max_samples, progress)
        reports.append({"name": part.name, **report})
    return {
        "spec": spec,
        "pairs": sum(r["pairs"] for r in reports),
        "with_disparity": sum(r["with_disparity"] for r in reports),
        "problems": [p for r in reports for p in r["problems"]],
        "datasets": reports,
    }
