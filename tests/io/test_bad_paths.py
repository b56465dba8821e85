"""Every reader: a missing file, an empty file and a directory each give one clear DataError line."""

import pytest

from ninet.io import (
    read_calib,
    read_disparity,
    read_image,
    read_kitti_calib,
    read_kitti_disparity,
    read_middlebury_calib,
    read_pfm,
    read_scaled_disparity,
)
from tests.io.helpers import raises_data_error

READERS = [
    pytest.param(read_pfm, ".pfm", (), id="read_pfm"),
    pytest.param(read_kitti_disparity, ".png", (), id="read_kitti_disparity"),
    pytest.param(read_image, ".png", (), id="read_image"),
    pytest.param(read_scaled_disparity, ".png", (8,), id="read_scaled_disparity"),
    pytest.param(read_middlebury_calib, ".txt", (), id="read_middlebury_calib"),
    pytest.param(read_kitti_calib, ".txt", (), id="read_kitti_calib"),
    pytest.param(read_calib, ".txt", (), id="read_calib"),
    pytest.param(read_disparity, ".pfm", (), id="read_disparity-.pfm"),
    pytest.param(read_disparity, ".png", (), id="read_disparity-.png"),
    pytest.param(read_disparity, ".npy", (), id="read_disparity-.npy"),
]


@pytest.mark.parametrize("read, suffix, args", READERS)
def test_missing_empty_and_directory(tmp_path, read, suffix, args):
    assert "no such file" in raises_data_error(read, tmp_path / f"missing{suffix}", *args)
    (tmp_path / f"empty{suffix}").write_bytes(b"")
    assert "empty file" in raises_data_error(read, tmp_path / f"empty{suffix}", *args)
    (tmp_path / f"dir{suffix}").mkdir()
    assert "is a directory" in raises_data_error(read, tmp_path / f"dir{suffix}", *args)
