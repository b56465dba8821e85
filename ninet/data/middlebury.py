"""Middlebury stereo: the 2014 layouts (MiddEval3 ``trainingF/H/Q``, ``testF/H/Q`` and the full
``Scene-perfect`` / ``Scene-imperfect`` folders), the 2005/2006 scene folders and the classic 2001/2003 ones.

2014: ``im0.png``, ``im1.png``, ``calib.txt`` (``ndisp``), ground truth ``disp0GT.pfm`` (MiddEval3)
or ``disp0.pfm``, occlusion ``mask0nocc.png`` (255 visible, 128 occluded, 0 unknown); ``inf`` = no GT.
``test*`` scenes have no public ground truth: pairs without disparity, not a problem.
2005/2006: ``view1.png`` (left), ``view5.png`` (right), ``disp1.png`` / ``disp5.png`` (left / right view
ground truth), 8-bit, disparity = value / scale, 0 = unknown; the scale, the file names and each scene's
year come from a ``scenes.json`` beside the scenes (:func:`read_scene_table`), else from a
``FullSize``/``HalfSize``/``ThirdSize`` folder above them (scale 1/2/3).
2001/2003: per-scene file names and an 8-bit ground truth scaled per scene (value / scale, 0 = unknown),
and where present the v2 evaluation masks ``eval_v2/nonocc.png``, ``all.png``, ``disc.png`` and the
right view's ground truth (``disp6``/``disp1``, for the left-right occlusion check). A ``scales.json``
beside the scenes overrides the built-in table.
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
#: 2001/2003 left-view ground truth → the right view's (for the left-right occlusion check)
RIGHT_GT_STEMS = {"disp2": "disp6", "disp0": "disp1"}
#: 2003 size suffixes: full, half, quarter → GT scale
SIZE_SCALE = {"F": 1, "H": 2, "Q": 4}
EVAL_MASKS = ("nonocc", "all", "disc")
#: 2005/2006 ``scenes.json`` keys with their defaults (the third-size two-view release)
SCENE_TABLE_DEFAULTS = {"left": "view1.png", "right": "view5.png", "disp_left": "disp1.png", "disp_right": "disp5.png"}
#: 2005/2006 release folders → GT scale
SIZE_FOLDER_SCALE = {"FullSize": 1, "HalfSize": 2, "ThirdSize": 3}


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
    from ninet.io.files import read_bytes

    path, data = read_bytes(path, "scales.json")
    try:
        table = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        from ninet.io.files import describe_start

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
    right_gt = None
    if gt.stem in RIGHT_GT_STEMS:
        stem = RIGHT_GT_STEMS[gt.stem]
        right_gt = next((p for p in (gt.with_name(stem + ext) for ext in (gt.suffix, ".pgm", ".png")) if p.exists()), None)
    record = PairRecord(
        left=left,
        right=right,
        split="2001-2003",
        name=scene.name,
        disparity=gt if gt.exists() else None,
        disparity_format="scaled",
        disparity_scale=scale,
        right_disparity=right_gt,
        masks=masks,
        extra={"scale": scale},
    )
    return record, ([] if gt.exists() else [f"{gt}: no ground truth for {scene.name}"])


def read_scene_table(path: Path) -> dict:
    """A 2005/2006 ``scenes.json`` (``{"scale": 3, "left": "view1.png", "right": "view5.png", "disp_left":
    "disp1.png", "disp_right": "disp5.png", "unknown": 0, "2005": [scenes…], "2006": [scenes…]}``) as
    ``{"scale": float, "left", "right", "disp_left", "disp_right": file names, "years": {scene: year}}``;
    missing names take :data:`SCENE_TABLE_DEFAULTS`.

    Raises:
        DataError: unreadable or not a JSON object, no positive ``scale``, a file name that is not a
        plain name, an ``unknown`` value other than 0 (the reader's convention), or a year that is not
        a list of scene names.
    """
    from ninet.io.files import describe_start, read_bytes

    path, data = read_bytes(path, "scenes.json")
    try:
        table = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise DataError(f"{path}: not a JSON scene table ({type(exc).__name__}): {describe_start(data)}") from None
    if not isinstance(table, dict):
        raise DataError(f"{path}: expected a JSON object, got a {type(table).__name__}")
    scale = table.get("scale")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale < float("inf"):
        raise DataError(f"{path}: \"scale\" must be a positive number (disparity = value / scale), got {scale!r}")
    if table.get("unknown", 0) != 0:
        raise DataError(f"{path}: \"unknown\" must be 0 (the value of pixels without ground truth), got {table['unknown']!r}")
    names = {}
    for key, default in SCENE_TABLE_DEFAULTS.items():
        name = table.get(key, default)
        if not isinstance(name, str) or not name or Path(name).name != name or "\0" in name:
            raise DataError(f"{path}: \"{key}\" must be a file name, got {name!r}")
        names[key] = name
    years = {}
    for year, scenes in table.items():
        if not re.fullmatch(r"(19|20)\d\d", year):
            continue
        if not isinstance(scenes, list) or not all(isinstance(scene, str) for scene in scenes):
            raise DataError(f"{path}: \"{year}\" must list scene names")
        years.update({scene: year for scene in scenes})
    return {"scale": float(scale), **names, "years": years}


def _scene_table(folder: Path, cache: dict[Path, dict | None]) -> dict | None:
    """The ``scenes.json`` of the folder holding 2005/2006 scenes (read once per folder), or None."""
    if folder not in cache:
        cache[folder] = read_scene_table(folder / "scenes.json") if (folder / "scenes.json").is_file() else None
    return cache[folder]


def _is_2005_scene(scene: Path, table: dict | None) -> bool:
    names = table or SCENE_TABLE_DEFAULTS
    return (scene / names["left"]).is_file() and (scene / names["right"]).is_file()


def _record_2005(scene: Path, table: dict | None) -> tuple[PairRecord, list[str]]:
    problems = []
    if table is not None:
        scale, names = table["scale"], table
        year = table["years"].get(scene.name, "2005-2006")
    else:
        names, year = SCENE_TABLE_DEFAULTS, "2005-2006"
        size = next((p.name for p in scene.parents if p.name in SIZE_FOLDER_SCALE), None)
        scale = float(SIZE_FOLDER_SCALE[size]) if size else 3.0
        if size is None:
            problems.append(f"{scene}: no scenes.json beside it and no FullSize/HalfSize/ThirdSize folder above: "
                            "ground truth read as third size (value / 3)")  # fmt: skip
    gt, right_gt = scene / names["disp_left"], scene / names["disp_right"]
    if not gt.exists():
        problems.append(f"{gt}: no ground truth for {scene.name}")
    record = PairRecord(
        left=scene / names["left"],
        right=scene / names["right"],
        split=year,
        name=scene.name,
        disparity=gt if gt.exists() else None,
        disparity_format="scaled",
        disparity_scale=scale,
        right_disparity=right_gt if right_gt.exists() else None,
        extra={"scale": scale, "year": year},
    )
    return record, problems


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
    unlabelled = scene.parent.name.startswith("test")  # MiddEval3 test scenes: no public ground truth
    return record, ([] if gt or unlabelled else [f"{scene}: no disp0GT.pfm / disp0.pfm ground truth"])


def scan_middlebury(root: Path) -> tuple[list[PairRecord], list[str]]:
    """Every Middlebury scene folder at ``root`` or up to two levels below it."""
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    overrides = read_scales(root / "scales.json") if (root / "scales.json").exists() else {}
    candidates = [root, *sorted(p for p in root.iterdir() if p.is_dir()), *sorted(p for p in root.glob("*/*") if p.is_dir())]
    records, problems, tables = [], [], {}
    for scene in candidates:
        if (scene / "im0.png").exists() and (scene / "im1.png").exists():
            record, issues = _record_2014(scene)
        elif _is_2005_scene(scene, table := _scene_table(scene.parent, tables)):
            record, issues = _record_2005(scene, table)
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
            f"{root}: no Middlebury scene folders (im0.png + im1.png, view1.png + view5.png, or a 2001/2003 scene"
            " such as tsukuba/, teddy/)"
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
