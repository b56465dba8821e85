"""What each real folder of the fixtures root (``../shared/data``) may be used for, written once.

Three roles (the fixtures' README): **validation** may select checkpoints, stop runs and decide
generator, augmentation and hyper-parameter choices; **test** is reported only, never trained on,
selected or tuned with; **unlabelled** pairs have no ground truth and may serve self- or
teacher-supervised training. :data:`FOLDERS` maps each folder (relative to the root) to its role and
the spec string that reads it; ``validation_specs(root)`` and friends give the specs of one role.

>>> validation_specs("/data")  # doctest: +SKIP
['middlebury:/data/middlebury2005_2006', 'drivingstereo:/data/drivingstereo']
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

from ninet.errors import DataError

ROLE_NAMES = ("validation", "test", "unlabelled")


class Folder(NamedTuple):
    """One folder of the fixtures root: its ``role`` and its spec as ``KIND:{path}[@OPTIONS]``."""

    role: str
    spec: str


#: folder (relative to the fixtures root) → role and spec, in the README's order
FOLDERS: dict[str, Folder] = {
    "middlebury2005_2006": Folder("validation", "middlebury:{path}"),
    "drivingstereo": Folder("validation", "drivingstereo:{path}"),
    "middlebury2014/MiddEval3/trainingQ": Folder("test", "middlebury:{path}"),
    "kitti2015": Folder("test", "kitti2015:{path}@training"),
    "kitti2012": Folder("test", "kitti2012:{path}@training"),
    "flyingthings3d": Folder("test", "sceneflow:{path}@all"),
    "sceneflow_flat": Folder("test", "folder:{path}"),
    "middlebury2001_2003": Folder("test", "middlebury:{path}"),
    "middlebury2014/MiddEval3/testQ": Folder("unlabelled", "middlebury:{path}"),
    "eth3d": Folder("unlabelled", "eth3d:{path}"),
    "karlsruhe": Folder("unlabelled", "karlsruhe:{path}"),
    "kitti_raw": Folder("unlabelled", "kitti_raw:{path}"),
}
#: folder → role
ROLES: dict[str, str] = {folder: entry.role for folder, entry in FOLDERS.items()}


def specs(root: str | os.PathLike, role: str) -> list[str]:
    """The spec strings of the folders of ``role`` that exist under ``root`` (absent ones are left out).

    Raises:
        DataError: ``role`` is not one of :data:`ROLE_NAMES`, or ``root`` is not a folder.
    """
    if role not in ROLE_NAMES:
        raise DataError(f"unknown data role '{role}': expected one of {', '.join(ROLE_NAMES)}")
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a folder (the real fixtures root, e.g. ../shared/data)")
    return [
        entry.spec.format(path=root / folder)
        for folder, entry in FOLDERS.items()
        if entry.role == role and (root / folder).is_dir()
    ]


def validation_specs(root: str | os.PathLike) -> list[str]:
    """Specs of the validation folders under ``root``: checkpoint selection and tuning may use them."""
    return specs(root, "validation")


def test_specs(root: str | os.PathLike) -> list[str]:
    """Specs of the test folders under ``root``: report only."""
    return specs(root, "test")


def unlabelled_specs(root: str | os.PathLike) -> list[str]:
    """Specs of the unlabelled folders under ``root``: pairs without ground truth."""
    return specs(root, "unlabelled")


def role_of(path: str | os.PathLike, root: str | os.PathLike) -> str | None:
    """The role of the folder holding ``path`` under ``root`` (the deepest listed one), or None when
    ``path`` is not inside a listed folder of ``root``."""
    path, root = Path(path).resolve(), Path(root).resolve()
    inside = [folder for folder in FOLDERS if path == root / folder or root / folder in path.parents]
    return FOLDERS[max(inside, key=len)].role if inside else None


def spec_roles(spec: str) -> dict[str, str]:
    """The listed folders a dataset spec reads, by their roles: ``{folder: role}`` for each path of
    ``spec`` that lies in (or is) a folder of :data:`FOLDERS` under any root (matched by the folder's
    name, e.g. ``…/kitti2015``); a path of no listed folder adds nothing. A ``proxy:DIR`` spec has
    the roles of the spec its proxies were made from.

    >>> spec_roles("kitti2015:/data/kitti2015@training")
    {'kitti2015': 'test'}
    """
    from ninet.data.spec import parse_specs

    found = {}
    for parsed in parse_specs(spec):
        if parsed.kind == "proxy":  # the pairs the proxies were made of
            from ninet.data.proxies import read_index

            try:
                found.update(spec_roles(read_index(Path(parsed.paths[0]))["teacher"]["spec"]))
            except (DataError, KeyError, TypeError):
                pass  # an unreadable index is refused where the data is opened
            continue
        for path in parsed.paths:
            path = Path(path)
            for root in path.parents:
                role = role_of(path, root)
                if role is not None:
                    folder = max((f for f in FOLDERS if path == root / f or root / f in path.parents), key=len)
                    found[folder] = role
                    break
    return found


def test_folders(spec: str) -> list[str]:
    """The test folders of the fixtures that ``spec`` reads (:func:`spec_roles`): training or selecting
    on them spoils their numbers, so the commands that would warn.

    >>> test_folders("kitti2015:/data/kitti2015,karlsruhe:/data/karlsruhe")
    ['kitti2015']
    """
    return [folder for folder, role in spec_roles(spec).items() if role == "test"]


test_specs.__test__ = False
test_folders.__test__ = False  # a role, not a pytest test, wherever it is imported
