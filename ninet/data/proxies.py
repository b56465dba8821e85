"""Teacher proxies: sparse disparity for real pairs without ground truth, where a classical matcher is sure.

Tonioni et al. (ICCV 2017) adapt a network on confidence-filtered SGM disparities; here the teacher
is the project's OpenCV SGBM (:func:`ninet.models.sgbm.sgbm_disparity`: its uniqueness ratio 10,
speckle filter and internal one-pixel left-right tolerance; :func:`ninet.pseudo_labels.sgbm_proxy`
runs it), and a pixel is kept only where

1. SGBM gives the left view a disparity ``d_L(x)``;
2. SGBM run on the mirrored pair gives the right view one, ``d_R``, at the pixel ``x − d_L(x)`` lands on;
3. the two agree, ``|d_L(x) − d_R(x − d_L(x))| ≤`` :data:`ninet.models.sgbm.LR_MAX_DIFF_PX`
   (:func:`ninet.models.sgbm.checked_sgbm`, with the band match's check,
   :func:`ninet.models.left_right.left_right_consistent`).

A proxy folder (``ninet proxies SPEC -o DIR``) holds one KITTI-format 16-bit PNG per pair (d · 256,
0 = no proxy) and :data:`INDEX` (JSON: the teacher's settings, and per pair the left and right image
paths, the proxy file and its density). The spec ``proxy:DIR`` reads it back as a dataset whose
ground truth is the proxies (``valid`` = the kept pixels), so ``ninet train --data proxy:DIR``
trains on them with the supervised losses, normal targets from the proxy disparity included.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ninet.data.base import PairDataset, PairRecord, Transform, select_split
from ninet.errors import DataError

#: the proxy folder's index file
INDEX = "proxies.json"
#: the format of :data:`INDEX`
INDEX_VERSION = 1
SPLITS = ("all",)


def write_index(root: Path, teacher: dict[str, Any], pairs: list[dict[str, Any]]) -> Path:
    """Write :data:`INDEX` under ``root``: the teacher's settings and one entry per pair (paths, density)."""
    from ninet.io.files import write_bytes

    body = {"format_version": INDEX_VERSION, "teacher": teacher, "pairs": pairs}
    return write_bytes(root / INDEX, json.dumps(body, indent=1).encode())


def read_index(root: Path) -> dict[str, Any]:
    """The index of a proxy folder.

    Raises:
        DataError: naming the file: missing, not JSON, or not a proxy index of this version.
    """
    path = root / INDEX
    if not path.is_file():
        raise DataError(f"{root}: not a proxy folder (no {INDEX}; make one with `ninet proxies SPEC -o {root}`)")
    try:
        index = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{path}: not a proxy index ({exc})") from None
    if not isinstance(index, dict) or not isinstance(index.get("pairs"), list):
        raise DataError(f"{path}: not a proxy index (no list of pairs)")
    if index.get("format_version") != INDEX_VERSION:
        raise DataError(f"{path}: proxy index version {index.get('format_version')!r}, this ninet reads {INDEX_VERSION}")
    for i, pair in enumerate(index["pairs"]):
        if not isinstance(pair, dict) or not all(isinstance(pair.get(k), str) for k in ("left", "right", "proxy")):
            raise DataError(f"{path}: pair {i} lacks its left, right or proxy path")
    return index


def proxy_records(root: str | os.PathLike) -> list[PairRecord]:
    """The pairs of a proxy folder, each with its proxy as KITTI-format ground truth.

    Raises:
        DataError: the index is unreadable, or names an image or proxy that does not exist.
    """
    root = Path(root)
    records = []
    for pair in read_index(root)["pairs"]:
        left, right, proxy = Path(pair["left"]), Path(pair["right"]), root / pair["proxy"]
        for path in (left, right, proxy):
            if not path.is_file():
                raise DataError(f"{root / INDEX}: names {path}, which does not exist (moved? run `ninet proxies` again)")
        records.append(PairRecord(left, right, name=pair.get("name", left.stem), disparity=proxy, disparity_format="kitti",
                                  extra={"proxy_density": pair.get("density"), "source": pair.get("dataset")}))  # fmt: skip
    return records


def proxies(root: str | os.PathLike, split: str = "all", transform: Transform | None = None, seed: int = 0) -> PairDataset:
    """The spec ``proxy:DIR``: the pairs of a proxy folder with their proxies as ground truth."""
    records = proxy_records(root)
    return PairDataset(select_split(records, split, SPLITS, f"{root}: proxies"), "proxy", transform, seed)
