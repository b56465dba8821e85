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


def read_scales(path: Path) -> dict[str, tuple[str, str, str, float]]:
    """A ``scales.json``: scene → ``{"left": NAME, "right": NAME, "gt": {NAME: SCALE, …}}`` (other keys and
    entries without ``"gt"`` are notes) as scene → ``(left, right, first ground truth, its scale)``.

    Raises:
        DataError: the file is unreadable, not JSON, or an entry with ``"gt"`` lacks a left/right name
        or a positive scale (names the scene).
    """
    from ninet.io._files import read_bytes

    path, data = read_bytes(path, "scales.json")
    try:
        table = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        from ninet.io._files import describe_start

        raise DataError(f"{path}: not a JSON scale table ({type(exc).__name__}): {describe_start(data)}") from None
    if not isinstance(table, dict):
        raise DataError(f"{path}: expected a JSON object of scenes, got a {type(table).__name__}")
    scales = {}
    for scene, entry in table.items():
        if not isinstance(entry, dict) or "gt" not in entry:
            continue  # notes such as "_note"
        left, right, gt = entry.get("left"), entry.get("right"), entry["gt"]
        if not (isinstance(left, str) and left.split() and isinstance(right, str) and right.split()):
            raise DataError(f"{path}: scene {scene!r} needs \"left\" and \"right\" file names")
        if not isinstance(gt, dict) or not gt:
            raise DataError(f"{path}: scene {scene!r}: \"gt\" must map a ground-truth file name to its scale")
        gt_name, scale = next(iter(gt.items()))
        if "\0" in left + right + gt_name:
            raise DataError(f"{path}: scene {scene!r}: a file name holds a NUL character")
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale < float("inf"):
            raise DataError(f"{path}: scene {scene!r}: the scale of {gt_name!r} must be positive, got {scale!r}")
        scales[scene] = (left.split()[0], right.split()[0], gt_name, float(scale))
    return scales


def _classic_entry(scene: Path, overrides: dict) -> tuple[str, str, str, float] | None:
    if scene.name in overrides:
        return overrides[scene.name]
    match = re.fullmatch(r"([a-z0-9]+?)([FHQ]?)", scene.name)
    if match and match.group(1) in CLASSIC_SCENES:
        left, right, gt, scale = CLASSIC_SCENES[match.group(1)]
        if match.group(2):
            scale = SIZE_SCALE[match.group(2)]
        return left, right, gt, scale
    return None


def _classic_record(
    scene: Path, entry: tuple[str, str, str, float], named_by: Path | None = None
) -> tuple[PairRecord | None, list[str]]:
    left_name, right_name, gt_name, scale = entry
    left, right, gt = _first_existing(scene, left_name), _first_existing(scene, right_name), scene / gt_name
    why = f" (named in {named_by})" if named_by is not None else ""
    missing = [f"{p}: missing{why}" for p in (left, right) if not p.exists()]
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
    overrides = read_scales(root / "scales.json") if (root / "scales.json").exists() else {}
    candidates = [root, *sorted(p for p in root.iterdir() if p.is_dir()), *sorted(p for p in root.glob("*/*") if p.is_dir())]
    records, problems = [], []
    for scene in candidates:
        if (scene / "im0.png").exists() and (scene / "im1.png").exists():
            record, issues = _record_2014(scene)
        elif (entry := _classic_entry(scene, overrides)) is not None:
            record, issues = _classic_record(scene, entry, root / "scales.json" if scene.name in overrides else None)
        else:
            continue
        problems += issues
        if record is not None:
            records.append(record)
    if not records:
        found = f"; {len(problems)} problem(s), the first: {problems[0]}" if problems else ""
        raise DataError(
            f"{root}: no Middlebury scene folders (im0.png + im1.png, or a 2001/2003 scene such as tsukuba/, teddy/)"
            + found
        )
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
