"""ETH3D two-view (Schöps et al., CVPR 2017) in its shipped layout.

``ROOT`` holds ``two_view_training/<scene>/`` and/or ``two_view_test/<scene>/`` (or ``ROOT`` is one of
them): ``im0.png`` (left), ``im1.png`` (right), greyscale content in 3-channel PNGs, and ``calib.txt``
(Middlebury 2014 format, ``ndisp``) where present. Ground truth, released apart, is read where a copy
has it: ``disp0GT.pfm`` (``inf`` = unknown) and ``mask0nocc.png`` (255 = visible, anything else
occluded) in the scene folder or in ``two_view_training_gt/<scene>/``. Pairs without it are unlabelled
(no ground truth; not a problem). Splits: ``training``, ``test``, ``all``.
"""

from __future__ import annotations

from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform, select_split
from ninet.errors import DataError

SPLIT_FOLDERS = {"two_view_training": "training", "two_view_test": "test"}
SPLITS = (*SPLIT_FOLDERS.values(), "all")


def _split_folders(root: Path) -> list[tuple[Path, str]]:
    if root.name in SPLIT_FOLDERS:
        return [(root, SPLIT_FOLDERS[root.name])]
    return [(root / name, split) for name, split in SPLIT_FOLDERS.items() if (root / name).is_dir()]


def _record(scene: Path, split: str) -> PairRecord:
    from ninet import io

    gt_dirs = (scene, scene.parent.parent / f"{scene.parent.name}_gt" / scene.name)
    gt_dir = next((d for d in gt_dirs if (d / "disp0GT.pfm").is_file()), None)
    mask = gt_dir / "mask0nocc.png" if gt_dir is not None else None
    calib = scene / "calib.txt"
    return PairRecord(
        left=scene / "im0.png",
        right=scene / "im1.png",
        split=split,
        name=scene.name,
        disparity=gt_dir / "disp0GT.pfm" if gt_dir is not None else None,
        disparity_format="pfm",
        occlusion=mask if mask is not None and mask.is_file() else None,
        occlusion_format="nocc_white",
        extra={
            "ndisp": io.read_middlebury_calib(calib).ndisp if calib.is_file() else None,
            "calib": str(calib) if calib.is_file() else None,
        },
    )


def scan_eth3d(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every ETH3D two-view scene under ``root`` and the problems found (files named)."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    folders = _split_folders(root)
    if not folders:
        raise DataError(f"{root}: no two_view_training/ or two_view_test/ folder (not an ETH3D two-view layout)")
    records, problems = [], []
    for folder, split in folders:
        for scene in sorted(p for p in folder.iterdir() if p.is_dir()):
            missing = [p for p in (scene / "im0.png", scene / "im1.png") if not p.is_file()]
            if missing:
                problems += [f"{p}: missing view of ETH3D scene {scene.name}" for p in missing]
                continue
            records.append(_record(scene, split))
    return records, problems


def eth3d(root: str | Path, split: str = "all", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The ETH3D two-view pairs of ``split`` ("training", "test" or "all") under ``root``."""
    records, problems = scan_eth3d(Path(root))
    return PairDataset(select_split(records, split, SPLITS, f"{root}: ETH3D"), "eth3d", transform, seed, problems)
