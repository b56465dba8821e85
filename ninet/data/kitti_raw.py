"""KITTI raw recordings (Geiger et al., IJRR 2013), synced and rectified: colour pairs, no ground truth.

``ROOT/<date>/<date>_drive_NNNN_sync/image_02/data/NNNNNNNNNN.png`` (left colour camera) and
``image_03/data/`` (right); calibration ``<date>/calib_cam_to_cam.txt`` (named in the record's
``extra``). ``ROOT`` may be the top folder, a date folder or one drive folder. Split: ``all``.
"""

from __future__ import annotations

from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform, drive_records, select_split
from ninet.data.folder import images_by_stem
from ninet.errors import DataError

LEFT, RIGHT = "image_02", "image_03"
SPLITS = ("all",)


def scan_kitti_raw(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every ``image_02``/``image_03`` frame pair under ``root`` (by drive, then frame) and the problems found."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    drives = sorted({p.parent for p in [root / LEFT, *root.rglob(LEFT)] if (p / "data").is_dir()})
    if not drives:
        raise DataError(f"{root}: no <drive>_sync/{LEFT}/data/ folder (not a KITTI raw layout)")
    records, problems = [], []
    for drive in drives:
        right_dir = drive / RIGHT / "data"
        rights = images_by_stem(right_dir) if right_dir.is_dir() else {}
        lefts = images_by_stem(drive / LEFT / "data")
        other = lambda frame, present: (right_dir if present.parent.parent.name == LEFT else drive / LEFT / "data") / present.name
        found, missed = drive_records(drive, lefts, rights, drive.parent / "calib_cam_to_cam.txt", other)
        records += found
        problems += missed
    return records, problems


def kitti_raw(root: str | Path, split: str = "all", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The KITTI raw pairs under ``root`` (unlabelled)."""
    records, problems = scan_kitti_raw(Path(root))
    return PairDataset(select_split(records, split, SPLITS, f"{root}: KITTI raw"), "kitti_raw", transform, seed, problems)
