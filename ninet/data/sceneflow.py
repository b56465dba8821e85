"""Scene Flow (FlyingThings3D, Monkaa, Driving) in the official folder layouts.

``ROOT`` holds ``frames_cleanpass/`` or ``frames_finalpass/`` and ``disparity/`` (one dataset), or
subfolders holding them (``FlyingThings3D/``, ``Monkaa/``, ``Driving/``, any names). Images are
``…/left/NNNN.png`` and ``…/right/NNNN.png``; disparity ``disparity/…/left/NNNN.pfm``. FlyingThings3D
has ``TRAIN``/``TEST`` in its paths (the official split); Monkaa and Driving are training data.
Folders written by ``ninet synth`` add ``normals/…/left/NNNN.pfm`` and ``occlusion/…/left/NNNN.png``.
"""

from __future__ import annotations

from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform
from ninet.errors import DataError

PASSES = {"clean": "frames_cleanpass", "final": "frames_finalpass"}
SPLITS = ("train", "test", "all")


def _subset(relative: Path) -> tuple[str, str]:
    """(subset name, split) of a frame path relative to ``frames_*pass``."""
    parts = relative.parts
    if parts and parts[0] in ("TRAIN", "TEST"):
        return "flyingthings3d", parts[0].lower()
    if any("focallength" in p for p in parts):
        return "driving", "train"
    return "monkaa", "train"


def scan_sceneflow(root: Path, pass_: str = "clean") -> tuple[list[PairRecord], list[str]]:
    """Every left/right frame pair under ``root`` and the problems found (files named)."""
    if pass_ not in PASSES:
        raise DataError(f"{root}: unknown Scene Flow pass '{pass_}' (choose {', '.join(PASSES)})")
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    frame_dirs = sorted(p for p in [root / PASSES[pass_], *root.glob(f"*/{PASSES[pass_]}")] if p.is_dir())
    if not frame_dirs:
        found = sorted(p.name for p in root.iterdir())[:8]
        raise DataError(f"{root}: no {PASSES[pass_]}/ folder (not a Scene Flow layout; found: {', '.join(found) or 'nothing'})")
    records, problems = [], []
    for frames in frame_dirs:
        base = frames.parent
        for left in sorted(frames.rglob("left/*.png")):
            relative = left.relative_to(frames)
            right = frames / relative.parent.parent / "right" / relative.name
            if not right.exists():
                problems.append(f"{right}: missing right view of {left}")
                continue
            stem = relative.with_suffix("")
            subset, split = _subset(relative)
            disparity = base / "disparity" / stem.with_suffix(".pfm")
            normals = base / "normals" / stem.with_suffix(".pfm")
            occlusion = base / "occlusion" / stem.with_suffix(".png")
            records.append(
                PairRecord(
                    left=left,
                    right=right,
                    split=split,
                    name=str(stem),
                    disparity=disparity if disparity.exists() else None,
                    normals=normals if normals.exists() else None,
                    occlusion=occlusion if occlusion.exists() else None,
                    extra={"subset": subset, "pass": pass_},
                )
            )
            if not disparity.exists():
                problems.append(f"{disparity}: missing disparity of {left}")
    return records, problems


def sceneflow(root: str | Path, split: str = "train", pass_: str = "clean", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The Scene Flow pairs of ``split`` ("train", "test" or "all") under ``root``."""
    if split not in SPLITS:
        raise DataError(f"{root}: Scene Flow has splits {', '.join(SPLITS)}, not '{split}'")
    records, problems = scan_sceneflow(Path(root), pass_)
    if split != "all":
        records = [r for r in records if r.split == split]
    return PairDataset(records, "sceneflow", transform, seed, problems)
