import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ninet.errors import ShapeError
from ninet.io import read_kitti_disparity, write_kitti_disparity
from tests.io.helpers import raises_data_error

KITTI_GT = [
    "kitti2015/training/disp_occ_0/000000_10.png",
    "kitti2015/training/disp_occ_0/000001_10.png",
    "kitti2015/training/disp_occ_0/000046_10.png",
    "kitti2012/training/disp_occ/000000_10.png",
    "kitti2012/training/disp_occ/000001_10.png",
]


def png(array: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", array)
    assert ok
    return encoded.tobytes()


@pytest.mark.parametrize("name", KITTI_GT)
def test_fixtures_match_opencv_divided_by_256(fixtures, name):
    raw = cv2.imread(str(fixtures / name), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.ndim == 2
    disparity, valid = read_kitti_disparity(fixtures / name)
    assert disparity.dtype == np.float32 and valid.dtype == bool and disparity.shape == valid.shape == raw.shape
    np.testing.assert_array_equal(disparity, raw / 256)  # k / 256 is exact in float32 for k < 2**16
    np.testing.assert_array_equal(valid, raw > 0)
    assert (disparity[~valid] == 0).all() and (disparity[valid] > 0).all()
    assert 0.10 < valid.mean() < 0.70
    assert disparity.max() < 256 and np.median(disparity[valid]) > 1


def test_write_follows_the_kitti_encoding(tmp_path):
    d = np.array([[1.0, 0.5, np.nan, np.inf], [-3.0, 300.0, 1 / 1024, 2.0 + 1 / 256]])
    valid = np.array([[True, False, True, True], [True, True, True, True]])
    write_kitti_disparity(tmp_path / "sub/d.png", d, valid)
    raw = cv2.imread(str(tmp_path / "sub/d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16
    np.testing.assert_array_equal(raw, [[256, 0, 0, 0], [0, 65535, 0, 513]])
    disparity, read_valid = read_kitti_disparity(tmp_path / "sub/d.png")
    np.testing.assert_array_equal(read_valid, raw > 0)
    assert disparity[0, 0] == 1.0 and disparity[1, 1] == 65535 / 256 and disparity[1, 3] == 2 + 1 / 256


@settings(max_examples=50, deadline=None)
@given(
    data=st.data(),
    shape=st.tuples(st.integers(1, 40), st.integers(1, 40)),
    with_mask=st.booleans(),
)
def test_write_read_is_the_identity_on_the_1_256_grid(data, shape, with_mask):
    steps = data.draw(hnp.arrays(np.uint16, shape, elements=st.integers(0, 65535)))
    disparity = steps.astype(np.float64) / 256
    valid = data.draw(hnp.arrays(bool, shape)) if with_mask else None
    expected_valid = (steps > 0) if valid is None else (steps > 0) & valid
    with tempfile.TemporaryDirectory() as tmp:
        write_kitti_disparity(Path(tmp) / "d.png", disparity, valid)
        out, out_valid = read_kitti_disparity(Path(tmp) / "d.png")
    np.testing.assert_array_equal(out_valid, expected_valid)
    np.testing.assert_array_equal(out, np.where(expected_valid, disparity, 0).astype(np.float32))


@pytest.mark.parametrize(
    "array, found",
    [
        (np.zeros((4, 5, 3), np.uint8), "got 8-bit 3-channel"),
        (np.zeros((4, 5), np.uint8), "got 8-bit single-channel"),
        (np.zeros((4, 5, 3), np.uint16), "got 16-bit 3-channel"),
        (np.zeros((4, 5, 4), np.uint16), "got 16-bit 4-channel"),
    ],
)
def test_wrong_png_kinds_say_what_they_are(tmp_path, array, found):
    path = tmp_path / "x.png"
    path.write_bytes(png(array))
    message = raises_data_error(read_kitti_disparity, path)
    assert "expected a 16-bit single-channel KITTI disparity PNG" in message and found in message


def test_a_colour_image_fixture_is_rejected(fixtures):
    path = fixtures / "kitti2015/training/image_2/000000_10.png"
    assert "got 8-bit 3-channel" in raises_data_error(read_kitti_disparity, path)


@pytest.mark.parametrize(
    "content, words",
    [
        (b"<!DOCTYPE html><html><body>Forbidden</body></html>", "HTML page"),
        (b"version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 9\n", "Git LFS pointer"),
        (b"\xff\xd8\xff\xe0 jpeg", "not a PNG file"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 30, "cannot decode"),
    ],
)
def test_not_a_png(tmp_path, content, words):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    assert words in raises_data_error(read_kitti_disparity, path)


def test_truncated_png(fixtures, tmp_path):
    data = (fixtures / KITTI_GT[0]).read_bytes()
    path = tmp_path / "cut.png"
    path.write_bytes(data[: len(data) // 2])
    assert "truncated or corrupt" in raises_data_error(read_kitti_disparity, path)


def test_write_rejects_bad_shapes(tmp_path):
    with pytest.raises(ShapeError):
        write_kitti_disparity(tmp_path / "d.png", np.zeros((2, 3, 1)))
    with pytest.raises(ShapeError):
        write_kitti_disparity(tmp_path / "d.png", np.zeros((2, 3)), np.ones((3, 2), bool))
