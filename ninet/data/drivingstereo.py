"""DrivingStereo (Yang et al., CVPR 2019) in its official layout.

``ROOT`` holds ``train-left-image/<drive>/<frame>.jpg``, ``train-right-image/<drive>/<frame>.jpg`` and
``train-disparity-map/<drive>/<frame>.png`` (and the same with ``test-``); calibration per drive in
``calib/half-image-calib/<drive>.txt`` (or ``full-image-calib/``), named in the record's ``extra``.
Disparity: uint16 PNG, value / 256, 0 = no ground truth (LiDAR-derived, sparse), as KITTI's.
Splits: ``train``, ``test`` (the release's halves), ``all``.
"""

from __future__ import annotations

from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform, select_split
from ninet.data.folder import images_by_stem
from ninet.errors import DataError

HALVES = ("train", "test")
SPLITS = (*HALVES, "all")
CALIB_DIRS = ("half-image-calib", "full-image-calib")


def _calib(root: Path, drive: str) -> Path | None:
    return next((p for p in (root / "calib" / d / f"{drive}.txt" for d in CALIB_DIRS) if p.is_file()), None)


def scan_drivingstereo(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every left/right frame pair under ``root`` and the problems found (files named)."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    halves = [half for half in HALVES if (root / f"{half}-left-image").is_dir()]
    if not halves:
        raise DataError(f"{root}: no train-left-image/ or test-left-image/ folder (not a DrivingStereo layout)")
    records, problems = [], []
    for half in halves:
        for drive_dir in sorted(p for p in (root / f"{half}-left-image").iterdir() if p.is_dir()):
            drive = drive_dir.name
            right_dir = root / f"{half}-right-image" / drive
            rights = images_by_stem(right_dir) if right_dir.is_dir() else {}
            calib = _calib(root, drive)
            for stem, left in images_by_stem(drive_dir).items():
                if stem not in rights:
                    problems.append(f"{right_dir / left.name}: missing right view of {left}")
                    continue
                disparity = root / f"{half}-disparity-map" / drive / f"{stem}.png"
                if not disparity.exists():
                    problems.append(f"{disparity}: missing disparity of {left}")
                records.append(
                    PairRecord(
                        left=left,
                        right=rights[stem],
                        split=half,
                        name=f"{drive}/{stem}",
                        disparity=disparity if disparity.exists() else None,
                        disparity_format="kitti",
                        extra={"drive": drive, "calib": str(calib) if calib else None},
                    )
                )
    return records, problems


def drivingstereo(root: str | Path, split: str = "all", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The DrivingStereo pairs of ``split`` ("train", "test" or "all") under ``root``."""
    records, problems = scan_drivingstereo(Path(root))
    return PairDataset(select_split(records, split, SPLITS, f"{root}: DrivingStereo"), "drivingstereo", transform, seed, problems)
