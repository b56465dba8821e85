import cv2
import numpy as np
import pytest

from ninet.io import read_disparity, read_kitti_disparity, read_pfm, write_pfm
from tests.io.helpers import raises_data_error


@pytest.mark.parametrize(
    "name", ["flyingthings3d/disparity/TEST/A/0000/left/0006.pfm", "sceneflow_flat/disparity/left/A-0032-0006.pfm"]
)
def test_pfm_fixtures(fixtures, name):
    disparity, valid = read_disparity(fixtures / name)
    assert disparity.shape == valid.shape == (540, 960) and disparity.dtype == np.float32 and valid.dtype == bool
    np.testing.assert_array_equal(disparity, read_pfm(fixtures / name))
    assert valid.all() and (disparity > 0).all()


def test_png_fixture_is_kitti(fixtures):
    path = fixtures / "kitti2015/training/disp_noc_0/000002_10.png"
    disparity, valid = read_disparity(path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(disparity, raw / 256)
    np.testing.assert_array_equal(valid, raw > 0)
    reference = read_kitti_disparity(path)
    np.testing.assert_array_equal(disparity, reference[0])


def test_pfm_non_finite_is_invalid_and_zero(tmp_path):
    d = np.array([[1.5, np.inf], [np.nan, 0.0]], dtype=np.float32)
    write_pfm(tmp_path / "d.PFM", d)  # extension is case-insensitive
    disparity, valid = read_disparity(tmp_path / "d.PFM")
    np.testing.assert_array_equal(valid, [[True, False], [False, True]])  # PFM: valid = finite (0 is a disparity)
    np.testing.assert_array_equal(disparity, [[1.5, 0.0], [0.0, 0.0]])


def test_three_channel_pfm_gives_the_first_channel(tmp_path):
    colour = np.stack([np.full((3, 4), 7.0), np.full((3, 4), -1.0), np.full((3, 4), 9.0)], axis=2).astype(np.float32)
    colour[0, 0, 0] = 2.5
    write_pfm(tmp_path / "c.pfm", colour)
    disparity, valid = read_disparity(tmp_path / "c.pfm")
    assert disparity.shape == (3, 4) and disparity.flags.c_contiguous and valid.all()
    np.testing.assert_array_equal(disparity, colour[:, :, 0])


@pytest.mark.parametrize("dtype", [np.float32, np.float64, ">f4", np.float16])
def test_npy_valid_is_finite_and_positive(tmp_path, dtype):
    d = np.array([[1.25, 0.0, -2.0], [np.nan, np.inf, 64.0]], dtype=dtype)
    np.save(tmp_path / "d.npy", d)
    disparity, valid = read_disparity(tmp_path / "d.npy")
    assert disparity.dtype == np.float32 and disparity.dtype.isnative and disparity.flags.c_contiguous
    np.testing.assert_array_equal(valid, [[True, False, False], [False, False, True]])
    np.testing.assert_array_equal(disparity, [[1.25, 0, 0], [0, 0, 64.0]])


def test_fortran_order_npy(tmp_path):
    d = np.asfortranarray(np.arange(1, 7, dtype=np.float32).reshape(2, 3))
    np.save(tmp_path / "f.npy", d)
    np.testing.assert_array_equal(read_disparity(tmp_path / "f.npy")[0], d)


@pytest.mark.parametrize(
    "array, words",
    [
        (np.zeros((2, 3, 1), np.float32), "expected a 2-D float disparity array (H, W), got shape (2, 3, 1)"),
        (np.zeros(4, np.float32), "got shape (4,)"),
        (np.zeros((2, 3), np.int32), "expected a 2-D float disparity array, got dtype int32"),
        (np.array([[None, 1.0]], dtype=object), "got dtype object"),
    ],
)
def test_npy_wrong_arrays(tmp_path, array, words):
    np.save(tmp_path / "d.npy", array, allow_pickle=True)
    assert words in raises_data_error(read_disparity, tmp_path / "d.npy")


def test_npy_huge_declared_shape_is_rejected_without_allocating(tmp_path):
    path = tmp_path / "d.npy"
    # a valid v1.0 header declaring 100000×100000 float64 (80 GB) over 48 bytes of data
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000, 100000), }"
    header = header.ljust(118) + b"\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 48)
    message = raises_data_error(read_disparity, path)
    assert "truncated .npy: header declares shape (100000, 100000) float64 (80000000000 bytes)" in message
    assert message.endswith("but only 48 bytes follow")


def test_npy_truncated_and_not_npy(tmp_path):
    path = tmp_path / "d.npy"
    np.save(path, np.ones((4, 4), np.float32))
    path.write_bytes(path.read_bytes()[:-10])
    assert "truncated .npy" in raises_data_error(read_disparity, path)
    path.write_bytes(b"<html><body>Not Found</body></html>")
    assert "not a NumPy .npy file: an HTML page" in raises_data_error(read_disparity, path)
    path.write_bytes(b"version https://git-lfs.github.com/spec/v1\n")
    assert "Git LFS pointer" in raises_data_error(read_disparity, path)
    path.write_bytes(b"\x93NUMPY\x01\x00\x10\x00{'descr': broken")
    assert "bad .npy header" in raises_data_error(read_disparity, path)


@pytest.mark.parametrize("name", ["d.tiff", "d.exr", "disparity"])
def test_unsupported_extension_lists_the_supported_ones(tmp_path, name):
    (tmp_path / name).write_bytes(b"\0" * 16)
    assert "supported: .pfm, .png, .npy" in raises_data_error(read_disparity, tmp_path / name)
