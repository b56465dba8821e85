"""KITTI Stereo 2012 and 2015 in their shipped layouts, and the mixed 2012+2015 set of the paper.

``ROOT`` (or ``ROOT/training``) holds, for 2015, ``image_2``, ``image_3``, ``disp_occ_0``,
``disp_noc_0`` (and ``obj_map``); for 2012, ``colored_0``, ``colored_1``, ``disp_occ``, ``disp_noc``.
Frames are ``NNNNNN_10.png``. ``ROOT/testing`` (no ground truth) is the ``test`` split. Samples with
a ``disp_noc`` file carry its occlusion (source ``kitti-noc``, :mod:`ninet.data.occlusion`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ninet.data.base import PairDataset, PairRecord, Transform
from ninet.errors import DataError

LAYOUTS = {
    "kitti2015": {"left": "image_2", "right": "image_3", "occ": "disp_occ_0", "noc": "disp_noc_0", "obj_map": "obj_map"},
    "kitti2012": {"left": "colored_0", "right": "colored_1", "occ": "disp_occ", "noc": "disp_noc", "obj_map": None},
}
#: the paper trains on 300 of the 394 KITTI 2012+2015 training pairs; the rest validate
TRAIN_FRACTION = 300 / 394
SPLIT_SEED = 20220310
SPLITS = ("train", "val", "training", "test", "all")
#: where ``ninet pseudo-normals`` caches the pseudo normals, inside the dataset root
PSEUDO_NORMALS_DIR = "pseudo_normals"


def _split_folder(root: Path, folder: str, left_dir: str) -> Path | None:
    """``root/training`` (or ``root`` itself when the user named the training folder), ``root/testing``."""
    if (root / folder / left_dir).is_dir():
        return root / folder
    if folder == "training" and (root / left_dir).is_dir() and root.name != "testing":
        return root
    return None


def scan_kitti(root: Path, year: str, gt: str = "occ", normals_dir: Path | None = None) -> tuple[list[PairRecord], list[str]]:
    """Every ``*_10`` pair of a KITTI root (training and testing), and the problems found.

    ``normals_dir``: the pseudo-normal cache (default ``ROOT/pseudo_normals``), read where present.
    """
    if gt not in ("occ", "noc"):
        raise DataError(f"{root}: KITTI ground truth is 'occ' or 'noc', not '{gt}'")
    layout = LAYOUTS[year]
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    records, problems = [], []
    found_any = False
    for folder, split in (("training", "training"), ("testing", "test")):
        base = _split_folder(root, folder, layout["left"])
        if base is None:
            continue
        found_any = True
        pseudo_dir = (normals_dir or root / PSEUDO_NORMALS_DIR) / year
        for left in sorted((base / layout["left"]).glob("*_10.png")):
            right = base / layout["right"] / left.name
            if not right.exists():
                problems.append(f"{right}: missing right view of {left}")
                continue
            disparity = base / layout[gt] / left.name
            has_gt = disparity.exists()
            # occluded = ground truth in disp_occ but not in disp_noc (with @noc: none, the file is the same)
            noc = base / layout["noc"] / left.name
            if split == "training" and not has_gt:
                problems.append(f"{disparity}: no '{layout[gt]}' ground truth for {left.name}")
            obj_map = base / layout["obj_map"] / left.name if layout["obj_map"] else None
            masks = {"obj_map": obj_map} if obj_map is not None and obj_map.exists() else {}
            records.append(
                PairRecord(
                    left=left,
                    right=right,
                    split=split,
                    name=f"{year}/{left.stem}",
                    disparity=disparity if has_gt else None,
                    disparity_format="kitti",
                    occlusion=noc if has_gt and noc.exists() else None,
                    occlusion_format="kitti_noc",
                    pseudo_normals=pseudo_dir / f"{left.stem}.npz",
                    masks=masks,
                    extra={"year": year, "gt": gt},
                )
            )
    if not found_any:
        raise DataError(f"{root}: no {layout['left']}/ folder (not a {year} layout: expected training/{layout['left']}, training/{layout['right']})")
    return records, problems


def train_val_split(records: list[PairRecord], seed: int = SPLIT_SEED) -> tuple[list[PairRecord], list[PairRecord]]:
    """The reproducible split of KITTI training pairs: a seeded permutation of the sorted frame names,
    the first ⌊n·300/394⌉ train, the rest validate (300/94 on the full 2012+2015 set)."""
    ordered = sorted(records, key=lambda r: r.name)
    order = np.random.default_rng(seed).permutation(len(ordered))
    n_train = int(round(len(ordered) * TRAIN_FRACTION))
    chosen = set(order[:n_train].tolist())
    train = [r for i, r in enumerate(ordered) if i in chosen]
    val = [r for i, r in enumerate(ordered) if i not in chosen]
    return train, val


def _select(records: list[PairRecord], split: str, root: str) -> list[PairRecord]:
    if split not in SPLITS:
        raise DataError(f"{root}: KITTI has splits {', '.join(SPLITS)}, not '{split}'")
    if split == "all":
        return records
    if split == "test":
        return [r for r in records if r.split == "test"]
    with_gt = [r for r in records if r.split == "training" and r.disparity is not None]
    if split == "training":
        return with_gt
    train, val = train_val_split(with_gt)
    chosen = train if split == "train" else val
    return [PairRecord(**{**r.__dict__, "split": split}) for r in chosen]


def kitti(
    root: str | Path,
    year: str,
    split: str = "train",
    gt: str = "occ",
    transform: Transform | None = None,
    seed: int = 0,
    normals_dir: str | Path | None = None,
) -> PairDataset:
    """KITTI ``year`` ("kitti2012" or "kitti2015") pairs of ``split``: "train"/"val" (the reproducible
    split of frames with ground truth), "training" (all with ground truth), "test", "all"."""
    records, problems = scan_kitti(Path(root), year, gt, Path(normals_dir) if normals_dir else None)
    return PairDataset(_select(records, split, str(root)), year, transform, seed, problems)


def kitti_mixed(
    root2012: str | Path,
    root2015: str | Path,
    split: str = "train",
    gt: str = "occ",
    transform: Transform | None = None,
    seed: int = 0,
    normals_dir: str | Path | None = None,
) -> PairDataset:
    """The mixed KITTI 2012+2015 set (paper §4.3): one split over the union of both training sets."""
    cache = Path(normals_dir) if normals_dir else None
    r12, p12 = scan_kitti(Path(root2012), "kitti2012", gt, cache)
    r15, p15 = scan_kitti(Path(root2015), "kitti2015", gt, cache)
    return PairDataset(_select(r12 + r15, split, f"{root2012},{root2015}"), "kitti", transform, seed, p12 + p15)
