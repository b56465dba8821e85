"""Middlebury stereo: the 2014 layouts (MiddEval3 ``trainingF/H/Q`` and the full ``Scene-perfect`` /
``Scene-imperfect`` folders) and the classic 2001/2003 scene folders.

2014: ``im0.png``, ``im1.png``, ``calib.txt`` (``ndisp``), ground truth ``disp0GT.pfm`` (MiddEval3)
or ``disp0.pfm``, occlusion ``mask0nocc.png`` (255 visible, 128 occluded, 0 unknown); ``inf`` = no GT.
2001/2003: per-scene file names and an 8-bit ground truth scaled per scene (value / scale, 0 = unknown),
and where present the v2 evaluation masks ``eval_v2/nonocc.png``, ``all.png``, ``disc.png``. A
``scales.json`` beside the scenes overrides the built-in table.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform
from ninet.errors import DataError

#: scene → (left, right, left-view ground truth, scale) for the 2001/2003 quarter-size releases
CLASSIC_SCENES = {
    "tsukuba": ("scene1.row3.col3.ppm", "scene1.row3.col4.ppm", "truedisp.row3.col3.pgm", 16),
    **{name: ("im2.ppm", "im6.ppm", "disp2.pgm", 8) for name in ("venus", "sawtooth", "barn1", "barn2", "bull", "poster")},
    "map": ("im0.pgm", "im1.pgm", "disp0.pgm", 8),
    **{name: ("im2.png", "im6.png", "disp2.pgm", 4) for name in ("teddy", "cones")},
}
#: 2003 size suffixes: full, half, quarter → GT scale
SIZE_SCALE = {"F": 1, "H": 2, "Q": 4}
EVAL_MASKS = ("nonocc", "all", "disc")


def _first_existing(folder: Path, name: str) -> Path:
    """``name``, or the same stem with .png/.ppm/.pgm, whichever exists."""
    for candidate in (folder / name, *(folder / (Path(name).stem + ext) for ext in (".png", ".ppm", ".pgm"))):
        if candidate.exists():
            return candidate
    return folder / name


def _classic_entry(scene: Path, overrides: dict) -> tuple[str, str, str, float] | None:
    if scene.name in overrides:
        entry = overrides[scene.name]
        gt_name, scale = next(iter(entry["gt"].items()))
        return entry["left"].split()[0], entry["right"].split()[0], gt_name, float(scale)
    match = re.fullmatch(r"([a-z0-9]+?)([FHQ]?)", scene.name)
    if match and match.group(1) in CLASSIC_SCENES:
        left, right, gt, scale = CLASSIC_SCENES[match.group(1)]
        if match.group(2):
            scale = SIZE_SCALE[match.group(2)]
        return left, right, gt, scale
    return None


def _classic_record(scene: Path, entry: tuple[str, str, str, float]) -> tuple[PairRecord | None, list[str]]:
    left_name, right_name, gt_name, scale = entry
    left, right, gt = _first_existing(scene, left_name), _first_existing(scene, right_name), scene / gt_name
    missing = [f"{p}: missing" for p in (left, right) if not p.exists()]
    if missing:
        return None, missing
    masks = {m: scene / "eval_v2" / f"{m}.png" for m in EVAL_MASKS if (scene / "eval_v2" / f"{m}.png").exists()}
    record = PairRecord(
        left=left,
        right=right,
        split="2001-2003",
        name=scene.name,
        disparity=gt if gt.exists() else None,
        disparity_format="scaled",
        disparity_scale=scale,
        masks=masks,
        extra={"scale": scale},
    )
    return record, ([] if gt.exists() else [f"{gt}: no ground truth for {scene.name}"])


def _record_2014(scene: Path) -> tuple[PairRecord, list[str]]:
    from ninet import io

    gt = next((p for p in (scene / "disp0GT.pfm", scene / "disp0.pfm") if p.exists()), None)
    mask = scene / "mask0nocc.png"
    calib = scene / "calib.txt"
    ndisp = io.read_middlebury_calib(calib).ndisp if calib.exists() else None
    resolution = scene.parent.name[-1] if re.fullmatch(r"(training|test|additional)[FHQ]", scene.parent.name) else "F"
    calibration = "imperfect" if scene.name.endswith("-imperfect") else "perfect"
    record = PairRecord(
        left=scene / "im0.png",
        right=scene / "im1.png",
        split=scene.parent.name if resolution != "F" or scene.parent.name.startswith(("training", "test")) else "2014",
        name=scene.name,
        disparity=gt,
        disparity_format="pfm",
        occlusion=mask if mask.exists() else None,
        occlusion_format="mask_nocc",
        extra={"ndisp": ndisp, "resolution": resolution, "calibration": calibration, "calib": str(calib) if calib.exists() else None},
    )
    return record, ([] if gt else [f"{scene}: no disp0GT.pfm / disp0.pfm ground truth"])


def scan_middlebury(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every Middlebury scene folder at ``root`` or up to two levels below it."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    overrides = json.loads((root / "scales.json").read_text()) if (root / "scales.json").exists() else {}
    overrides = {k: v for k, v in overrides.items() if isinstance(v, dict) and "gt" in v}
    candidates = [root, *sorted(p for p in root.iterdir() if p.is_dir()), *sorted(p for p in root.glob("*/*") if p.is_dir())]
    records, problems = [], []
    for scene in candidates:
        if (scene / "im0.png").exists() and (scene / "im1.png").exists():
            record, issues = _record_2014(scene)
        elif (entry := _classic_entry(scene, overrides)) is not None:
            record, issues = _classic_record(scene, entry)
        else:
            continue
        problems += issues
        if record is not None:
            records.append(record)
    if not records:
        raise DataError(f"{root}: no Middlebury scene folders (im0.png + im1.png, or a 2001/2003 scene such as tsukuba/, teddy/)")
    return records, problems


def middlebury(
    root: str | Path,
    resolution: str | None = None,
    calibration: str | None = None,
    transform: Transform | None = None,
    seed: int = 0,
) -> PairDataset:
    """Middlebury scenes under ``root``; 2014 scenes filtered by ``resolution`` ("F", "H", "Q") and
    ``calibration`` ("perfect", "imperfect") when given."""
    records, problems = scan_middlebury(Path(root))
    if resolution is not None:
        if resolution not in SIZE_SCALE:
            raise DataError(f"{root}: Middlebury resolution is F, H or Q, not '{resolution}'")
        records = [r for r in records if r.extra.get("resolution", resolution) == resolution]
    if calibration is not None:
        records = [r for r in records if r.extra.get("calibration", calibration) == calibration]
    return PairDataset(records, "middlebury", transform, seed, problems)
