"""What every file-backed dataset shares: a list of pair records, loading one into arrays, turning it into a sample."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from torch.utils.data import Dataset

from ninet.data.sample import StereoSample
from ninet.errors import DataError

#: an augmentation: (arrays, rng) → arrays, see :mod:`ninet.data.augment`
Transform = Callable[[dict[str, Any], np.random.Generator], dict[str, Any]]


@dataclass(frozen=True)
class PairRecord:
    """Where one pair and its ground truth live on disk.

    ``disparity_format``: ``"auto"`` (by extension, :func:`ninet.io.read_disparity`), ``"kitti"``,
    ``"pfm"``, ``"npy"`` or ``"scaled"`` (8-bit value / ``disparity_scale``, Middlebury 2001/2003).
    ``occlusion_format``: ``"occluded"`` (nonzero = occluded), ``"mask_nocc"`` (Middlebury 2014
    ``mask0nocc``: 255 visible, 128 occluded, 0 unknown). ``masks``: extra masks, white (255) = in.
    """

    left: Path
    right: Path
    split: str = "all"
    name: str = ""
    disparity: Path | None = None
    disparity_format: str = "auto"
    disparity_scale: float = 1.0
    occlusion: Path | None = None
    occlusion_format: str = "occluded"
    normals: Path | None = None
    pseudo_normals: Path | None = None
    masks: dict[str, Path] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


def read_gt_disparity(record: PairRecord) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth disparity (H, W) float32 px and valid (H, W) bool of a record."""
    from ninet import io

    path = record.disparity
    if record.disparity_format == "scaled":
        return io.read_scaled_disparity(path, record.disparity_scale)
    if record.disparity_format == "kitti":
        return io.read_kitti_disparity(path)
    disparity, valid = io.read_disparity(path)
    return disparity, valid & np.isfinite(disparity) & (disparity > 0)


def read_mask(path: Path, fmt: str = "occluded") -> tuple[np.ndarray, np.ndarray]:
    """A mask image → ``(mask, known)`` bool (H, W); see :class:`PairRecord` for the formats."""
    from ninet import io

    grey = io.read_image(path)[..., 0]
    if fmt == "mask_nocc":
        return grey == 128, grey > 0
    if fmt == "white":
        return grey == 255, np.ones_like(grey, dtype=bool)
    return grey > 0, np.ones_like(grey, dtype=bool)


class PairDataset(Dataset):
    """A dataset of :class:`PairRecord`; yields :class:`StereoSample` (optionally augmented).

    Args:
        records: the pairs, in a deterministic order.
        name: the dataset's name in metadata and reports.
        transform: an augmentation applied to the arrays, with a per-(seed, epoch, index) RNG.
        seed: base seed of the augmentation RNG.
        problems: what the scan found wrong (files named), for ``ninet data check``.
    """

    def __init__(
        self,
        records: list[PairRecord],
        name: str,
        transform: Transform | None = None,
        seed: int = 0,
        problems: list[str] | None = None,
    ):
        self.records = records
        self.name = name
        self.transform = transform
        self.seed = seed
        self.epoch = 0
        self.problems = list(problems or [])

    def __len__(self) -> int:
        return len(self.records)

    def set_epoch(self, epoch: int) -> None:
        """Augmentations of epoch ``epoch`` (a resumed run sets the same epoch to get the same crops)."""
        self.epoch = epoch

    def splits(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for record in self.records:
            counts[record.split] = counts.get(record.split, 0) + 1
        return counts

    def load_arrays(self, index: int) -> dict[str, Any]:
        """The record's arrays: images (H, W, 3) uint8, disparity/valid/normals/occlusion (H, W[, 3])."""
        from ninet import io
        from ninet.data.normals import normals_from_disparity_np

        record = self.records[index]
        left, right = io.read_image(record.left), io.read_image(record.right)
        if left.shape != right.shape:
            raise DataError(f"{record.right}: size {right.shape[1]}×{right.shape[0]} differs from the left view {record.left} ({left.shape[1]}×{left.shape[0]})")
        h, w = left.shape[:2]
        arrays: dict[str, Any] = {"left": left, "right": right}
        if record.disparity is not None:
            disparity, valid = read_gt_disparity(record)
            if disparity.shape != (h, w):
                raise DataError(f"{record.disparity}: disparity is {disparity.shape[1]}×{disparity.shape[0]}, images are {w}×{h}")
            arrays["disparity"], arrays["valid"] = disparity.astype(np.float32), valid
        if record.normals is not None:
            normals = io.read_pfm(record.normals)
            arrays["normals"], arrays["normal_valid"] = normals, np.isfinite(normals).all(-1) & (np.abs(normals).sum(-1) > 0)
        elif record.pseudo_normals is not None and record.pseudo_normals.exists():
            from ninet.data.pseudo_normals import read_pseudo_normals

            arrays.update(read_pseudo_normals(record.pseudo_normals, (h, w)))
        elif "disparity" in arrays:
            arrays["normals"], arrays["normal_valid"] = normals_from_disparity_np(arrays["disparity"], arrays["valid"])
        if record.occlusion is not None:
            occlusion, known = read_mask(record.occlusion, record.occlusion_format)
            arrays["occlusion"] = occlusion
            if "valid" in arrays and record.occlusion_format == "mask_nocc":
                arrays["valid"] = arrays["valid"] & known
        for key, path in record.masks.items():
            # KITTI obj_map: object ids, 0 = background; evaluation masks: white = in
            arrays.setdefault("masks", {})[key] = read_mask(path, "occluded" if key == "obj_map" else "white")[0]
        masks = arrays.get("masks", {})
        if "occlusion" not in arrays and "nonocc" in masks and "all" in masks:  # Middlebury v2 masks
            arrays["occlusion"] = masks["all"] & ~masks["nonocc"]
        return arrays

    def meta(self, index: int) -> dict[str, Any]:
        record = self.records[index]
        meta = {"dataset": self.name, "split": record.split, "index": index, "name": record.name}
        for key in ("left", "right", "disparity", "occlusion", "normals"):
            value = getattr(record, key)
            meta[key] = str(value) if value is not None else None
        return {**meta, **record.extra}

    def __getitem__(self, index: int) -> StereoSample:
        arrays = self.load_arrays(index)
        if self.transform is not None:
            arrays = self.transform(arrays, np.random.default_rng((self.seed, self.epoch, index)))
        return StereoSample.from_numpy(**arrays, meta=self.meta(index))
