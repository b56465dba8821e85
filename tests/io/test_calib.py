import dataclasses
import re

import numpy as np
import pytest

from ninet.geometry import depth_from_disparity
from ninet.io import KittiCalib, MiddleburyCalib, read_calib, read_intrinsics, read_kitti_calib, read_middlebury_calib
from tests.io.helpers import raises_data_error
from tests.samples import MIDDLEBURY_2014

KITTI_OBJECT = "kitti_calib/object/training/calib/000000.txt"


# KITTI raw calib_cam_to_cam.txt layout (2011_09_26), as the raw-data devkit ships it
KITTI_CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_00: 1.392000e+03 5.120000e+02
K_00: 9.842439e+02 0.000000e+00 6.900000e+02 0.000000e+00 9.808141e+02 2.331966e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_00: -3.728755e-01 2.037299e-01 2.219027e-03 1.383707e-03 -7.233722e-02
R_00: 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00
T_00: 2.573699e-16 -1.059758e-16 1.614870e-16
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_02: 1.392000e+03 5.120000e+02
K_02: 9.597910e+02 0.000000e+00 6.960217e+02 0.000000e+00 9.569251e+02 2.241806e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_02: -3.691481e-01 1.968681e-01 1.353473e-03 5.677587e-04 -6.770705e-02
R_02: 9.999758e-01 -5.267463e-03 -4.552439e-03 5.251945e-03 9.999804e-01 -3.413835e-03 4.570332e-03 3.389843e-03 9.999838e-01
T_02: 5.956621e-02 2.900141e-04 2.577209e-03
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_03: 1.392000e+03 5.120000e+02
K_03: 9.037596e+02 0.000000e+00 6.957519e+02 0.000000e+00 9.019653e+02 2.242509e+02 0.000000e+00 0.000000e+00 1.000000e+00
D_03: -3.639558e-01 1.788651e-01 6.029694e-04 -3.922424e-04 -5.382460e-02
R_03: 9.995599e-01 1.699522e-02 -2.431313e-02 -1.704422e-02 9.998531e-01 -1.809756e-03 2.427880e-02 2.223358e-03 9.997028e-01
T_03: -4.731050e-01 5.551470e-03 -5.250882e-03
S_rect_03: 1.242000e+03 3.750000e+02
R_rect_03: 9.998321e-01 -7.193136e-03 1.685599e-02 7.232804e-03 9.999712e-01 -2.293585e-03 -1.683901e-02 2.415116e-03 9.998553e-01
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""


def kitti_line(text: str, key: str) -> np.ndarray:
    """Reference: the numbers after 'KEY:' on its line."""
    line = next(line for line in text.splitlines() if line.startswith(key + ":"))
    return np.array(line.split()[1:], dtype=np.float64)


# --- Middlebury / ETH3D ------------------------------------------------------------------------


@pytest.mark.parametrize("scene", ["delivery_area_1l", "playground_1l"])
def test_eth3d_fixtures_against_the_text(fixtures, scene):
    path = fixtures / "eth3d_calib/two_view_training" / scene / "calib.txt"
    text = path.read_text()
    values = dict(re.findall(r"^(\w+)=(.*)$", text, re.MULTILINE))
    cam0 = np.array(re.findall(r"[-\d.e+]+", values["cam0"]), dtype=float).reshape(3, 3)

    for calib in (read_middlebury_calib(path), read_calib(path)):
        assert isinstance(calib, MiddleburyCalib)
        np.testing.assert_array_equal(calib.cam0, cam0)
        assert calib.cam0.shape == calib.cam1.shape == (3, 3) and calib.cam0[2, 2] == 1
        assert calib.focal == cam0[0, 0] and calib.cx == cam0[0, 2] and calib.cy == cam0[1, 2]
        assert calib.baseline == float(values["baseline"]) and 50 < calib.baseline < 70  # mm
        assert calib.doffs == float(values["doffs"])
        assert (calib.width, calib.height, calib.ndisp) == tuple(int(values[k]) for k in ("width", "height", "ndisp"))
        assert calib.vmin is None and calib.vmax is None and calib.extra == {}


def test_middlebury_2014_with_every_key(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY_2014)
    calib = read_calib(path)
    assert isinstance(calib, MiddleburyCalib)
    np.testing.assert_array_equal(calib.cam1, [[3997.684, 0, 1307.839], [0, 3997.684, 1011.728], [0, 0, 1]])
    assert (calib.doffs, calib.baseline, calib.width, calib.height) == (131.111, 193.001, 2964, 1988)
    assert (calib.ndisp, calib.vmin, calib.vmax) == (280, 31.0, 257.0)
    assert calib.extra == {"isint": "0", "dyavg": "0.918", "dymax": "1.516"}
    assert (calib.focal, calib.cx, calib.cy) == (3997.684, 1176.728, 1011.728)
    # Z = f · baseline / (d + doffs), metres (the file's baseline is in millimetres): the one formula, in geometry
    disparity = np.array([[100.0, 0.0, -200.0], [np.nan, np.inf, -131.5]], dtype=np.float32)
    depth = depth_from_disparity(disparity, calib.intrinsics)
    assert depth.shape == (2, 3)
    np.testing.assert_allclose(depth[0, :2], [0.193001 * 3997.684 / 231.111, 0.193001 * 3997.684 / 131.111], rtol=1e-6)
    assert np.isnan(depth[0, 2]) and np.isnan(depth[1]).all()  # d + doffs ≤ 0, NaN, inf: no finite depth


def test_calib_is_frozen_and_read_only(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY_2014)
    calib = read_middlebury_calib(path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        calib.baseline = 1.0
    with pytest.raises(ValueError):
        calib.cam0[0, 0] = 1.0


@pytest.mark.parametrize(
    "text, words",
    [
        (MIDDLEBURY_2014.replace("baseline=193.001\n", ""), "lacks baseline"),
        (MIDDLEBURY_2014.replace("doffs=131.111\n", "").replace("width=2964\n", ""), "lacks doffs, width"),
        (MIDDLEBURY_2014.replace("; 0 0 1]\ncam1", "]\ncam1"), "cam0 is not a 3×3 matrix"),
        (MIDDLEBURY_2014.replace("3997.684 0 1307", "3997.684 x 1307"), "cam1 has a non-numeric entry"),
        (MIDDLEBURY_2014.replace("width=2964", "width=29.5"), "width is not an integer: '29.5'"),
        (MIDDLEBURY_2014.replace("baseline=193.001", "baseline=far"), "baseline is not a number: 'far'"),
        (MIDDLEBURY_2014 + "just some words\n", "line 13: expected 'key=value'"),
    ],
)
def test_bad_middlebury_files(tmp_path, text, words):
    path = tmp_path / "calib.txt"
    path.write_text(text)
    assert words in raises_data_error(read_middlebury_calib, path)


# --- KITTI -------------------------------------------------------------------------------------


def test_kitti_object_fixture(fixtures):
    path = fixtures / KITTI_OBJECT
    text = path.read_text()
    p2, p3 = kitti_line(text, "P2").reshape(3, 4), kitti_line(text, "P3").reshape(3, 4)
    for calib in (read_kitti_calib(path), read_calib(path)):
        assert isinstance(calib, KittiCalib)
        np.testing.assert_array_equal(calib.P2, p2)
        np.testing.assert_array_equal(calib.P3, p3)
        assert (calib.focal, calib.cx, calib.cy) == (p2[0, 0], p2[0, 2], p2[1, 2])
        assert calib.baseline == pytest.approx((45.75831 + 334.1081) / 707.0493) and abs(calib.baseline - 0.537) < 1e-3
        assert set(calib.extra) == {"P0", "P1", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"}
        assert calib.extra["P0"].shape == (3, 4) and calib.extra["R0_rect"].shape == (3, 3)
        np.testing.assert_array_equal(calib.extra["Tr_velo_to_cam"].ravel(), kitti_line(text, "Tr_velo_to_cam"))
        # Z = f · B / d, metres: 10 px at f ≈ 707 px, B ≈ 0.537 m is ≈ 38 m
        depth = depth_from_disparity(np.array([[10.0, 0.0]]), calib.intrinsics)
        # f·B = P2[0, 3] − P3[0, 3]; d = 0: no finite depth
        assert depth[0, 0] == pytest.approx((45.75831 + 334.1081) / 10) and np.isnan(depth[0, 1])


def test_kitti_raw_cam_to_cam(tmp_path):
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(KITTI_CAM_TO_CAM)
    calib = read_calib(path)
    assert isinstance(calib, KittiCalib)
    np.testing.assert_array_equal(calib.P2, kitti_line(KITTI_CAM_TO_CAM, "P_rect_02").reshape(3, 4))
    np.testing.assert_array_equal(calib.P3, kitti_line(KITTI_CAM_TO_CAM, "P_rect_03").reshape(3, 4))
    assert calib.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377) and 0.53 < calib.baseline < 0.54
    assert calib.focal == 721.5377 and calib.cx == 609.5593 and calib.cy == 172.854
    assert "calib_time" not in calib.extra and "P_rect_02" not in calib.extra and "P_rect_03" not in calib.extra
    assert calib.extra["K_00"].shape == (3, 3) and calib.extra["P_rect_00"].shape == (3, 4)
    assert calib.extra["S_rect_02"].tolist() == [1242.0, 375.0] and calib.extra["corner_dist"].shape == (1,)
    assert read_kitti_calib(path).baseline == calib.baseline


@pytest.mark.parametrize(
    "drop, words",
    [("P_rect_03", "lacks P3 (looked for P3 or P_rect_03)"), ("P_rect_02", "lacks P2 (looked for P2 or P_rect_02)")],
)
def test_kitti_missing_projection_names_the_key(tmp_path, drop, words):
    path = tmp_path / "calib.txt"
    path.write_text("\n".join(line for line in KITTI_CAM_TO_CAM.splitlines() if not line.startswith(drop + ":")))
    assert words in raises_data_error(read_kitti_calib, path)


def test_kitti_bad_lines(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("P2: 1 2 3\nP3: " + " ".join(["1"] * 12) + "\n")
    assert "P2 must hold 12 numbers (a 3×4 projection), got 3" in raises_data_error(read_kitti_calib, path)
    path.write_text(KITTI_CAM_TO_CAM + "no colon here\n")
    assert "expected 'KEY: numbers'" in raises_data_error(read_kitti_calib, path)


# --- bad files, every reader -------------------------------------------------------------------


@pytest.mark.parametrize("read", [read_calib, read_middlebury_calib, read_kitti_calib])
@pytest.mark.parametrize(
    "content, words",
    [
        (b"<!DOCTYPE html>\n<html><body>404</body></html>\n", "HTML page"),
        (b"version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 9\n", "Git LFS pointer"),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "not UTF-8 text"),
    ],
)
def test_not_a_calibration_file(tmp_path, read, content, words):
    path = tmp_path / "calib.txt"
    path.write_bytes(content)
    assert words in raises_data_error(read, path)


def test_read_calib_rejects_unknown_text(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text("focal: 700\nbaseline: 0.5\n")
    message = raises_data_error(read_calib, path)
    assert "no 'cam0=' line" in message and "'P2:' or 'P_rect_02:'" in message


# --- → Intrinsics (ninet.geometry), baseline in metres ----------------------------------------


def test_kitti_intrinsics(fixtures):
    intr = read_intrinsics(fixtures / KITTI_OBJECT)
    # P2: 707.0493 0 604.0814 45.75831 / 0 707.0493 180.5066 …; P3[0, 3] = −334.1081
    assert intr.fx == intr.fy == pytest.approx(707.0493)
    assert (intr.cx, intr.cy) == pytest.approx((604.0814, 180.5066))
    assert intr.baseline == pytest.approx((45.75831 + 334.1081) / 707.0493)  # metres, ≈ 0.537
    assert 0.5 < intr.baseline < 0.6 and intr.doffs == 0.0 and intr.size is None
    assert intr == read_kitti_calib(fixtures / KITTI_OBJECT).intrinsics


@pytest.mark.parametrize(
    "scene, values",
    [
        ("delivery_area_1l", (541.764, 553.869, 232.396, 0.0599101, (489, 942))),
        ("playground_1l", (542.019, 541.836, 255.198, 0.0595549, (490, 941))),
    ],
)
def test_eth3d_intrinsics(fixtures, scene, values):
    intr = read_intrinsics(fixtures / "eth3d_calib/two_view_training" / scene / "calib.txt")
    focal, cx, cy, baseline_m, size = values
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == pytest.approx((focal, focal, cx, cy))
    assert intr.baseline == pytest.approx(baseline_m)  # calib.txt: millimetres → metres
    assert intr.doffs == 0.0 and intr.size == size  # (height, width)


def test_middlebury_intrinsics_keep_doffs_and_size(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(
        "cam0=[3997.684 0 1176.728; 0 3990.5 1011.728; 0 0 1]\ncam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n"
        "doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\n"
    )
    intr = read_intrinsics(path)
    assert (intr.fx, intr.fy, intr.cx, intr.cy) == (3997.684, 3990.5, 1176.728, 1011.728)
    assert intr.baseline == pytest.approx(0.193001) and intr.doffs == 131.111 and intr.size == (1988, 2964)


def test_intrinsics_that_cannot_describe_a_camera(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY_2014.replace("baseline=193.001", "baseline=-5"))
    assert read_middlebury_calib(path).baseline == -5.0  # the record holds what the file says
    assert "baseline must be > 0 (metres)" in raises_data_error(read_intrinsics, path)
