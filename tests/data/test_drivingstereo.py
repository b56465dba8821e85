"""DrivingStereo in its official layout, on the real fixtures and on layouts built here."""

import shutil

import cv2
import numpy as np
import pytest
import torch

from ninet.data.drivingstereo import drivingstereo
from ninet.errors import DataError
from tests.data.photometric import warp_error

DRIVE = "2018-07-09-16-11-56"
FIRST = f"{DRIVE}_2018-07-09-16-11-56-502"


def test_frames_split_sizes_and_calib(fixtures):
    data = drivingstereo(fixtures / "drivingstereo")
    assert len(data) == 10 and not data.problems and data.splits() == {"train": 10}
    assert data.records[0].name == f"{DRIVE}/{FIRST}" and data.records[0].left.suffix == ".jpg"
    assert data.records[0].extra["calib"].endswith(f"calib/half-image-calib/{DRIVE}.txt")
    assert all(r.disparity is not None and r.disparity_format == "kitti" for r in data.records)
    assert len(drivingstereo(fixtures / "drivingstereo", "test")) == 0
    with pytest.raises(DataError, match="not 'val'"):
        drivingstereo(fixtures / "drivingstereo", "val")


def test_disparity_is_uint16_over_256_and_zero_is_unknown(fixtures):
    root = fixtures / "drivingstereo"
    sample = drivingstereo(root)[0]
    raw = cv2.imread(str(root / "train-disparity-map" / DRIVE / f"{FIRST}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw[258, 620] == 5688  # read by hand: 5688 / 256 = 22.22 px
    assert sample.disparity[0, 258, 620].item() == 5688 / 256
    assert torch.equal(sample.valid[0], torch.from_numpy(raw > 0))
    torch.testing.assert_close(sample.disparity[0], torch.from_numpy(raw / np.float32(256)))
    assert tuple(sample.left.shape) == (3, 400, 881) and 0.15 < sample.valid.float().mean() < 0.28


def test_photometric_check(fixtures):
    root = fixtures / "drivingstereo"
    sample = drivingstereo(root)[0]
    left = cv2.imread(str(root / "train-left-image" / DRIVE / f"{FIRST}.jpg"))
    right = cv2.imread(str(root / "train-right-image" / DRIVE / f"{FIRST}.jpg"))
    disparity, valid = sample.disparity[0].numpy(), sample.valid[0].numpy()
    assert warp_error(left, right, disparity, valid) < warp_error(left, right, disparity, valid, 3.0)


def test_missing_files_are_named(fixtures, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(fixtures / "drivingstereo", root)
    (root / "train-right-image" / DRIVE / f"{FIRST}.jpg").unlink()
    gone = sorted((root / "train-disparity-map" / DRIVE).iterdir())[-1]
    gone.unlink()
    data = drivingstereo(root)
    assert len(data) == 9 and len(data.problems) == 2
    assert any(f"{FIRST}.jpg: missing right view" in p for p in data.problems)
    assert any(f"{gone}: missing disparity" in p for p in data.problems)
    with pytest.raises(DataError, match="not a DrivingStereo layout"):
        drivingstereo(tmp_path)
