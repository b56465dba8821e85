"""The Karlsruhe sequences (Geiger et al., the predecessor of KITTI): rectified greyscale pairs, no ground truth.

One folder per drive (``2010_03_09_drive_0023/``) with ``I1_NNNNNN.png`` (left) and ``I2_NNNNNN.png``
(right) and ``calib.txt`` (named in the record's ``extra``); ``ROOT`` is a drive folder or holds drive
folders at any depth. Images come out as three equal RGB channels. Split: ``all``.
"""

from __future__ import annotations

from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform, drive_records, select_split
from ninet.errors import DataError

SPLITS = ("all",)


def scan_karlsruhe(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every ``I1_``/``I2_`` pair under ``root`` (by drive folder, then frame) and the problems found."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    drives = sorted({p.parent for p in root.rglob("I[12]_*.png")})
    if not drives:
        raise DataError(f"{root}: no I1_NNNNNN.png / I2_NNNNNN.png pairs (not a Karlsruhe sequence folder)")
    records, problems = [], []
    for drive in drives:
        lefts = {p.name[3:]: p for p in sorted(drive.glob("I1_*.png"))}
        rights = {p.name[3:]: p for p in sorted(drive.glob("I2_*.png"))}
        other = lambda frame, present: drive / (("I2_" if present.name.startswith("I1_") else "I1_") + frame)
        found, missed = drive_records(drive, lefts, rights, drive / "calib.txt", other)
        records += found
        problems += missed
    return records, problems


def karlsruhe(root: str | Path, split: str = "all", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The Karlsruhe pairs under ``root`` (unlabelled)."""
    records, problems = scan_karlsruhe(Path(root))
    return PairDataset(select_split(records, split, SPLITS, f"{root}: Karlsruhe"), "karlsruhe", transform, seed, problems)
