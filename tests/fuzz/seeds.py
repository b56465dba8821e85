"""Valid seed samples of every fuzzed file type, written with the project's own writers, plus real
fixture files where the shared fixtures are present (``tests/conftest.py``'s ``FIXTURES``)."""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import cv2
import numpy as np

from tests.conftest import FIXTURES, ROOT
from tests.samples import MIDDLEBURY_2014

MIDDLEBURY_CALIB = MIDDLEBURY_2014.encode()
MIDDLEBURY_MINIMAL = b"cam0=[700 0 320; 0 700 240; 0 0 1]\ncam1=[700 0 330; 0 700 240; 0 0 1]\ndoffs=10\nbaseline=100\nwidth=640\nheight=480\n"

_P = "7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03"
KITTI_OBJECT_CALIB = (
    f"P0: {_P}\nP1: {_P}\nP2: {_P}\nP3: {_P.replace('4.485728e+01', '-3.395242e+02')}\n"
    "R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01\n"
    f"Tr_velo_to_cam: {_P}\nTr_imu_to_velo: {_P}\n"
).encode()
KITTI_RAW_CALIB = (
    "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\nS_02: 1.392000e+03 5.120000e+02\n"
    f"P_rect_02: {_P}\nP_rect_03: {_P.replace('4.485728e+01', '-3.395242e+02')}\n"
).encode()


def picture(height: int, width: int, seed: int, channels: int = 3) -> np.ndarray:
    """A smooth scene with texture and noise (compresses like a photo, not like noise)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    layers = [np.sin(x / (5 + 3 * c) + c) * np.cos(y / (7 + c)) for c in range(channels)]
    image = 128 + 90 * np.stack(layers, -1) + rng.normal(0, 6, (height, width, channels))
    return np.clip(image, 0, 255).astype(np.uint8)


def encode(ext: str, array: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(ext, array)
    assert ok
    return encoded.tobytes()


def _fixtures(*names: str) -> list[tuple[str, bytes]]:
    """``(label, bytes)`` of the fixture files that exist (none without the shared fixtures)."""
    return [(f"fixture:{name}", (FIXTURES / name).read_bytes()) for name in names if (FIXTURES / name).is_file()]


def written(write, suffix: str, *args, **kwargs) -> bytes:
    """What a project writer puts in a file."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"seed{suffix}"
        write(path, *args, **kwargs)
        return path.read_bytes()


@functools.cache
def image_seeds() -> list[tuple[str, bytes]]:
    from ninet.io import write_image

    return [
        ("png-rgb", written(write_image, ".png", picture(24, 32, 0))),
        ("png-grey", written(write_image, ".png", picture(24, 32, 1, 1)[:, :, 0])),
        ("png-rgba", encode(".png", picture(20, 30, 2, 4))),
        ("png-16bit", encode(".png", picture(20, 30, 3).astype(np.uint16) * 257)),
        ("jpeg", written(write_image, ".jpg", picture(48, 64, 4))),
        ("ppm", encode(".ppm", picture(24, 32, 5))),
        ("pgm", encode(".pgm", picture(24, 32, 6, 1))),
        ("png-kitti-size", written(write_image, ".png", picture(375, 1242, 7))),
        *_fixtures(
            "kitti2015/training/image_2/000000_10.png",
            "middlebury2001_2003/tsukuba/scene1.row3.col3.ppm",
            "textures/kodak_kodim01.jpg",
            "middlebury2001_2003/map/im0.pgm",
        ),
    ]


def disparity(height: int, width: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 250, (height, width))
    d[rng.random((height, width)) < 0.3] = 0
    return d


@functools.cache
def kitti_png_seeds() -> list[tuple[str, bytes]]:
    from ninet.io import write_kitti_disparity

    return [
        ("kitti-24x32", written(write_kitti_disparity, ".png", disparity(24, 32, 0))),
        ("kitti-60x80", written(write_kitti_disparity, ".png", disparity(60, 80, 1))),
        *_fixtures("kitti2015/training/disp_occ_0/000000_10.png"),
    ]


@functools.cache
def pfm_seeds() -> list[tuple[str, bytes]]:
    from ninet.io import write_pfm

    specials = disparity(24, 32, 2).astype(np.float32)
    specials[0, :4] = [np.nan, np.inf, -np.inf, -0.0]
    colour = np.random.default_rng(3).normal(size=(8, 10, 3)).astype(np.float32)
    ft3d_style = b"Pf \n32 24 \n-1.0\n" + np.ascontiguousarray(specials[::-1], "<f4").tobytes()
    return [
        ("pfm-grey-le", written(write_pfm, ".pfm", specials)),
        ("pfm-colour-be", written(write_pfm, ".pfm", colour, little_endian=False)),
        ("pfm-1x1", written(write_pfm, ".pfm", np.ones((1, 1), np.float32))),
        ("pfm-ft3d-header", ft3d_style),
        *_fixtures("flyingthings3d/disparity/TRAIN/A/0000/left/0006.pfm"),
    ]


@functools.cache
def npy_seeds() -> list[tuple[str, bytes]]:
    """(H, W, 3) normals as ``ninet infer`` writes them (``normals.npy``), and the other layouts np.save makes."""
    from ninet.io.npy import write_npy

    normals = np.random.default_rng(4).normal(size=(6, 8, 3)).astype(np.float32)
    normals[0, 0] = np.nan
    return [
        ("npy-normals-f32", written(write_npy, ".npy", normals)),
        ("npy-normals-f64-be", written(write_npy, ".npy", normals.astype(">f8"))),
        ("npy-normals-fortran", written(write_npy, ".npy", np.asfortranarray(normals))),
        ("npy-normals-1x1", written(write_npy, ".npy", np.ones((1, 1, 3), np.float16))),
    ]


@functools.cache
def middlebury_calib_seeds() -> list[tuple[str, bytes]]:
    return [
        ("middlebury-2014", MIDDLEBURY_CALIB),
        ("middlebury-minimal", MIDDLEBURY_MINIMAL),
        *_fixtures(
            "eth3d_calib/two_view_training/playground_1l/calib.txt",
            "eth3d_calib/two_view_training/delivery_area_1l/calib.txt",
        ),
    ]


@functools.cache
def kitti_calib_seeds() -> list[tuple[str, bytes]]:
    return [
        ("kitti-object", KITTI_OBJECT_CALIB),
        ("kitti-raw", KITTI_RAW_CALIB),
        *_fixtures("kitti_calib/object/training/calib/000000.txt"),
    ]


#: the tiny model the checkpoint seeds hold (variant, width, max_disp)
TINY_MODEL = ("baseline", 0.03, 32)


@functools.cache
def checkpoint_seeds() -> list[tuple[str, bytes]]:
    import torch

    import ninet
    from ninet.checkpoint import export_checkpoint

    variant, width, max_disp = TINY_MODEL
    torch.manual_seed(0)
    model = ninet.create_model(variant, width=width, max_disp=max_disp)
    with tempfile.TemporaryDirectory() as folder:
        full = ninet.save_checkpoint(Path(folder) / "tiny.safetensors", model, metrics={"epe": 1.5}, steps=3)
        half = export_checkpoint(full, Path(folder) / "tiny-fp16.safetensors")
        return [("checkpoint-fp32", full.read_bytes()), ("checkpoint-fp16", half.read_bytes())]


@functools.cache
def variant_seeds() -> list[tuple[str, bytes]]:
    return [(f"variants/{path.name}", path.read_bytes()) for path in sorted((ROOT / "variants").glob("*.toml"))]
