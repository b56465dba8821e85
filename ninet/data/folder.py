"""A custom folder of pairs: two folders (``left``/``right`` anywhere below the root) or two globs.

Two-folder form: every directory named ``left`` (or ``im0``, ``image_2``, ``colored_0``) below
``ROOT`` with a sibling ``right`` (``im1``, ``image_3``, ``colored_1``); files are paired by name.
Ground truth, optional, is found in a sibling tree whose first component starts with ``disp`` (or
``gt``), e.g. ``ROOT/disparity/left/NAME.pfm`` beside ``ROOT/RGB_cleanpass/left/NAME.png``: PFM,
KITTI 16-bit PNG or ``.npy``. An ``occlusion*/left/NAME.png`` tree gives occlusion masks.

Glob form: ``left=GLOB`` and ``right=GLOB`` (relative to ``ROOT``, one ``*`` each), paired by the
text the ``*`` matched; ``disp=GLOB`` optional.
"""

from __future__ import annotations

import glob
from pathlib import Path

from ninet.data.base import PairDataset, PairRecord, Transform
from ninet.errors import DataError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp")
DISPARITY_EXTS = (".pfm", ".png", ".npy")
VIEW_NAMES = {"left": "right", "im0": "im1", "image_2": "image_3", "colored_0": "colored_1", "l": "r"}


def images_by_stem(folder: Path) -> dict[str, Path]:
    """The image files of ``folder`` keyed by stem."""
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_EXTS and p.is_file()}


def _sibling_trees(root: Path, relative: Path, prefixes: tuple[str, ...]) -> list[Path]:
    """Folders ``root/<tree>/<relative minus its first part>`` for trees whose name starts with a prefix."""
    rest = Path(*relative.parts[1:]) if len(relative.parts) > 1 else relative
    trees = [p for p in sorted(root.iterdir()) if p.is_dir() and p.name.lower().startswith(prefixes)]
    return [tree / rest for tree in trees if (tree / rest).is_dir()]


def _find(folders: list[Path], stem: str, exts: tuple[str, ...]) -> Path | None:
    for folder in folders:
        for ext in exts:
            if (folder / f"{stem}{ext}").exists():
                return folder / f"{stem}{ext}"
    return None


def scan_two_folders(root: Path) -> tuple[list[PairRecord], list[str]]:
    left_dirs = sorted(p for p in [root, *root.rglob("*")] if p.is_dir() and p.name.lower() in VIEW_NAMES)
    records, problems = [], []
    for left_dir in left_dirs:
        right_dir = left_dir.parent / VIEW_NAMES[left_dir.name.lower()]
        if not right_dir.is_dir():
            continue
        relative = left_dir.relative_to(root)
        disp_dirs = _sibling_trees(root, relative, ("disp", "gt")) if len(relative.parts) > 1 else []
        occ_dirs = _sibling_trees(root, relative, ("occ",)) if len(relative.parts) > 1 else []
        rights, lefts = images_by_stem(right_dir), images_by_stem(left_dir)
        problems += [f"{left_dir / right.name}: missing left view of {right}" for stem, right in rights.items()
                     if stem not in lefts]  # fmt: skip
        for stem, left in lefts.items():
            if stem not in rights:
                problems.append(f"{right_dir / left.name}: missing right view of {left}")
                continue
            disparity = _find(disp_dirs, stem, DISPARITY_EXTS)
            occlusion = _find(occ_dirs, stem, (".png",))
            records.append(PairRecord(left=left, right=rights[stem], split=str(relative.parent) if relative.parent != Path(".") else "all",
                                      name=str(relative.parent / stem), disparity=disparity, occlusion=occlusion))  # fmt: skip
    return records, problems


def glob_by_key(pattern: str, root: Path | None = None) -> dict[str, Path]:
    """Files matching ``pattern`` (one ``*``, relative to ``root`` if given) keyed by the text the ``*`` matched."""
    if pattern.count("*") != 1:
        raise DataError(f"{root or pattern}: glob '{pattern}' must contain exactly one '*'")
    head, tail = pattern.split("*")
    base = root if root is not None else Path()
    found = sorted(base.glob(pattern)) if root is not None else sorted(Path(p) for p in glob.glob(pattern))
    names = {str(p.relative_to(base)) if root is not None else str(p): p for p in found}
    return {name[len(head) : len(name) - len(tail)]: p for name, p in names.items()}


def scan_globs(root: Path, left: str, right: str, disp: str | None = None) -> tuple[list[PairRecord], list[str]]:
    lefts, rights = glob_by_key(left, root), glob_by_key(right, root)
    disps = glob_by_key(disp, root) if disp else {}
    records, problems = [], []
    for key, path in lefts.items():
        if key not in rights:
            problems.append(f"{root / right.replace('*', key)}: missing right view of {path}")
            continue
        records.append(PairRecord(left=path, right=rights[key], name=key, disparity=disps.get(key)))
    return records, problems


def folder(
    root: str | Path,
    left: str | None = None,
    right: str | None = None,
    disp: str | None = None,
    transform: Transform | None = None,
    seed: int = 0,
) -> PairDataset:
    """Pairs under ``root``: by globs when ``left`` and ``right`` are given, else by left/right folders."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a folder")
    if (left is None) != (right is None):
        raise DataError(f"{root}: give both left= and right= globs, or neither")
    records, problems = scan_globs(root, left, right, disp) if left else scan_two_folders(root)
    if not records:
        raise DataError(f"{root}: no stereo pairs found (expected left/ and right/ folders, or left=GLOB and right=GLOB)")
    return PairDataset(records, "folder", transform, seed, problems)
