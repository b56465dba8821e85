"""Small valid dataset layouts (folder, KITTI 2015, Middlebury 2014 and 2001/2003), written with the
project's writers, and the strategy that mutates, deletes or replaces one of their files."""

from __future__ import annotations

import functools
import io
import json
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from tests.conftest import FIXTURES
from tests.fuzz import mutators as m
from tests.fuzz import seeds
from tests.fuzz.targets import calib_special, image_special, pfm_special


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


@functools.cache
def trees() -> dict[str, tuple[str, dict[str, bytes]]]:
    """name → (spec kind, {relative path: bytes}): small valid layouts written with the project's writers."""
    from ninet.io import write_image, write_kitti_disparity, write_pfm

    h, w = 24, 32
    image = lambda seed: seeds.written(write_image, ".png", seeds.picture(h, w, seed))
    disparity = seeds.disparity(h, w, 0).astype(np.float32)
    occlusion = seeds.written(write_image, ".png", ((disparity == 0) * 255).astype(np.uint8))
    scales = (
        (FIXTURES / "middlebury2001_2003/scales.json").read_bytes()
        if FIXTURES.is_dir()
        else json.dumps(
            {
                "_note": "value / scale",
                "tsukuba": {
                    "left": "scene1.row3.col3.ppm",
                    "right": "scene1.row3.col4.ppm",
                    "gt": {"truedisp.row3.col3.pgm": 16},
                },
            }
        ).encode()
    )
    ppm = lambda seed: seeds.encode(".ppm", seeds.picture(h, w, seed))
    return {
        "folder": (
            "folder",
            {
                "frames/left/a.png": image(1),
                "frames/right/a.png": image(2),
                "frames/left/b.png": image(3),
                "frames/right/b.png": image(4),
                "disparity/left/a.pfm": seeds.written(write_pfm, ".pfm", disparity),
                "disparity/left/b.npy": _npy(disparity),
                "occlusion/left/a.png": occlusion,
            },
        ),
        "kitti2015": (
            "kitti2015",
            {
                "training/image_2/000000_10.png": image(5),
                "training/image_3/000000_10.png": image(6),
                "training/disp_occ_0/000000_10.png": seeds.written(write_kitti_disparity, ".png", disparity),
            },
        ),
        "middlebury2014": (
            "middlebury",
            {
                "trainingQ/Scene/im0.png": image(7),
                "trainingQ/Scene/im1.png": image(8),
                "trainingQ/Scene/calib.txt": seeds.MIDDLEBURY_MINIMAL,
                "trainingQ/Scene/mask0nocc.png": occlusion,
                "trainingQ/Scene/disp0GT.pfm": seeds.written(
                    write_pfm, ".pfm", np.where(disparity > 0, disparity, np.inf)
                ),
            },
        ),
        "middlebury-classic": (
            "middlebury",
            {
                "scales.json": scales,
                "tsukuba/scene1.row3.col3.ppm": ppm(9),
                "tsukuba/scene1.row3.col4.ppm": ppm(10),
                "tsukuba/truedisp.row3.col3.pgm": seeds.encode(".pgm", (disparity * 4).astype(np.uint8)),
            },
        ),
    }


def special(relative: str, data: bytes) -> list[st.SearchStrategy]:
    if relative.endswith(".pfm"):
        return pfm_special(data)
    if relative.endswith(".txt"):
        return calib_special(data)
    if relative.endswith((".png", ".ppm", ".pgm")):
        return image_special(data)
    return []


@st.composite
def mutated_tree(draw):
    name = draw(st.sampled_from(sorted(trees())))
    _, files = trees()[name]
    relative = draw(st.sampled_from(sorted(files)))
    deleted = m.Mutant("delete", b"")
    mutant = draw(st.one_of(m.generic(files[relative]), st.just(deleted), *special(relative, files[relative])))
    return name, relative, (None if mutant is deleted else mutant)


def write_tree(root: Path, files: dict[str, bytes], relative: str | None = None, mutant=None, delete=False) -> None:
    for path, data in files.items():
        target = root / path
        target.parent.mkdir(parents=True, exist_ok=True)
        if path != relative:
            target.write_bytes(data)
        elif not delete:
            if mutant.data is None:
                target.mkdir()
            else:
                target.write_bytes(mutant.data)


def read_dataset(spec: str):
    """``ninet data check``'s report, then every sample of the dataset loaded."""
    from ninet.data.check import check_dataset
    from ninet.data.spec import open_dataset

    report = check_dataset(spec, split="all")
    dataset = open_dataset(spec, split="all")
    return report, [dataset.load_arrays(i) for i in range(len(dataset))]
