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
    ``right_disparity``: the right view's ground truth, same format (for the left-right occlusion check);
    None: ``…/right/NAME`` beside a ``…/left/NAME`` ground truth where that exists (Scene Flow, folders).
    ``occlusion_format``: ``"occluded"`` (nonzero = occluded), ``"mask_nocc"`` (Middlebury 2014
    ``mask0nocc``: 255 visible, 128 occluded, 0 unknown), ``"nocc_white"`` (ETH3D ``mask0nocc``: 255
    visible, anything else occluded), ``"kitti_noc"`` (KITTI ``disp_noc``: occluded = ground truth in
    ``disparity`` but not in this file). ``masks``: extra masks, white (255) = in.
    No ground truth (unlabelled pairs, KITTI test frames): ``disparity`` None; the sample's ``valid`` is
    all False (:attr:`ninet.data.sample.StereoSample.has_disparity` False).
    """

    left: Path
    right: Path
    split: str = "all"
    name: str = ""
    disparity: Path | None = None
    disparity_format: str = "auto"
    disparity_scale: float = 1.0
    right_disparity: Path | None = None
    occlusion: Path | None = None
    occlusion_format: str = "occluded"
    normals: Path | None = None
    pseudo_normals: Path | None = None
    masks: dict[str, Path] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


def read_gt_disparity(record: PairRecord, path: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth disparity (H, W) float32 px and valid (H, W) bool of a record (or of ``path``, another
    file in the record's format: its right view's ground truth)."""
    from ninet import io

    path = record.disparity if path is None else path
    if record.disparity_format == "scaled":
        return io.read_scaled_disparity(path, record.disparity_scale)
    if record.disparity_format == "kitti":
        return io.read_kitti_disparity(path)
    disparity, valid = io.read_disparity(path)
    return disparity, valid & np.isfinite(disparity) & (disparity > 0)


def right_view_disparity(record: PairRecord) -> Path | None:
    """The right view's ground truth of a record, if it exists (see :class:`PairRecord`)."""
    if record.right_disparity is not None:
        return record.right_disparity if record.right_disparity.exists() else None
    path = record.disparity
    if path is None or record.disparity_format in ("scaled", "kitti") or path.parent.name != "left":
        return None
    right = path.parent.parent / "right" / path.name
    return right if right.exists() else None


def drive_records(
    drive: Path, lefts: dict[str, Path], rights: dict[str, Path], calib: Path, missing: Callable[[str, Path], Path]
) -> tuple[list[PairRecord], list[str]]:
    """Pair one recorded drive's views by frame key into unlabelled records, and name the unpaired frames.

    Args:
        drive: the drive folder (its name prefixes each record's name, ``drive/frame``).
        lefts, rights: frame key → image path of each view.
        calib: the drive's calibration file, named in each record's ``extra`` where it exists.
        missing: ``missing(frame, present)`` → the path the absent view of ``frame`` should have had.
    """
    problems = [f"{missing(frame, p)}: missing left view of {p}" for frame, p in rights.items() if frame not in lefts]
    records = []
    for frame, left in lefts.items():
        if frame not in rights:
            problems.append(f"{missing(frame, left)}: missing right view of {left}")
            continue
        extra = {"drive": drive.name, "calib": str(calib) if calib.is_file() else None}
        records.append(PairRecord(left=left, right=rights[frame], name=f"{drive.name}/{Path(frame).stem}", extra=extra))
    return records, problems


def select_split(records: list[PairRecord], split: str, splits: tuple[str, ...], where: str) -> list[PairRecord]:
    """The records of ``split`` ("all": every record) of a layout whose splits are ``splits``.

    Raises:
        DataError: ``split`` is not one of ``splits`` (``where`` starts the message: the root and the layout).
    """
    if split not in splits:
        raise DataError(f"{where} has split(s) {', '.join(splits)}, not '{split}'")
    return list(records) if split == "all" else [r for r in records if r.split == split]


def read_mask(path: Path, fmt: str = "occluded") -> tuple[np.ndarray, np.ndarray]:
    """A mask image → ``(mask, known)`` bool (H, W); see :class:`PairRecord` for the formats."""
    from ninet import io

    grey = io.read_image(path)[..., 0]
    if fmt == "mask_nocc":
        return grey == 128, grey > 0
    if fmt == "white":
        return grey == 255, np.ones_like(grey, dtype=bool)
    if fmt == "nocc_white":
        return grey != 255, np.ones_like(grey, dtype=bool)
    return grey > 0, np.ones_like(grey, dtype=bool)


class PairDataset(Dataset):
    """A dataset of :class:`PairRecord`; yields :class:`StereoSample` (optionally augmented).

    Args:
        records: the pairs, in a deterministic order.
        name: the dataset's name in metadata and reports.
        transform: an augmentation applied to the arrays, with a per-(seed, epoch, index) RNG.
        seed: base seed of the augmentation RNG.
        problems: what the scan found wrong (files named), for ``ninet data check``.
        derive_occlusion: where a pair has no occlusion mask of its own, derive one by a left-right check
            of the ground truth (:mod:`ninet.data.occlusion`; ``ninet eval`` sets it, training has no use for it).
    """

    def __init__(
        self,
        records: list[PairRecord],
        name: str,
        transform: Transform | None = None,
        seed: int = 0,
        problems: list[str] | None = None,
        derive_occlusion: bool = False,
    ):
        self.records = records
        self.name = name
        self.transform = transform
        self.seed = seed
        self.epoch = 0
        self.problems = list(problems or [])
        self.derive_occlusion = derive_occlusion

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
        if record.occlusion is not None and record.occlusion_format == "kitti_noc":
            if "valid" in arrays:
                arrays["occlusion"], arrays["occlusion_source"] = self._kitti_occlusion(record, arrays["valid"]), "kitti-noc"
        elif record.occlusion is not None:
            occlusion, known = read_mask(record.occlusion, record.occlusion_format)
            if occlusion.shape != (h, w):
                raise DataError(f"{record.occlusion}: mask is {occlusion.shape[1]}×{occlusion.shape[0]}, images are {w}×{h}")
            arrays["occlusion"] = occlusion
            if "valid" in arrays and record.occlusion_format == "mask_nocc":
                arrays["valid"] = arrays["valid"] & known
        for key, path in record.masks.items():
            # KITTI obj_map: object ids, 0 = background; evaluation masks: white = in
            arrays.setdefault("masks", {})[key] = read_mask(path, "occluded" if key == "obj_map" else "white")[0]
        masks = arrays.get("masks", {})
        if "occlusion" not in arrays and "nonocc" in masks and "all" in masks:  # Middlebury v2 masks
            arrays["occlusion"] = masks["all"] & ~masks["nonocc"]
        if "occlusion" not in arrays and "disparity" in arrays and self.derive_occlusion:
            derived = self._derived_occlusion(record, arrays["disparity"], arrays["valid"])
            if derived is not None:
                arrays["occlusion"], arrays["occlusion_source"] = derived
        return arrays

    @staticmethod
    def _kitti_occlusion(record: PairRecord, valid: np.ndarray) -> np.ndarray:
        from ninet import io
        from ninet.data.occlusion import kitti_occlusion

        _, noc_valid = io.read_kitti_disparity(record.occlusion)
        if noc_valid.shape != valid.shape:
            raise DataError(f"{record.occlusion}: size {noc_valid.shape[1]}×{noc_valid.shape[0]} differs from {record.disparity}")
        return kitti_occlusion(valid, noc_valid)

    @staticmethod
    def _derived_occlusion(record: PairRecord, disparity: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, str] | None:
        """A left-right check of the ground truth (:func:`ninet.data.occlusion.derived_occlusion`)."""
        from ninet.data.occlusion import derived_occlusion

        path = right_view_disparity(record)
        right = read_gt_disparity(record, path) if path is not None else None
        if right is not None and right[0].shape != disparity.shape:
            right = None  # a right ground truth of another size is not this pair's
        return derived_occlusion(disparity, valid, right)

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
