"""KITTI raw synced+rectified drives: image_02 / image_03 colour pairs without ground truth."""

import cv2
import numpy as np
import pytest

from ninet.data.kitti_raw import kitti_raw
from ninet.errors import DataError

DRIVE = "2011_09_26_drive_0002_sync"


def test_pairs_from_any_level_of_the_layout(fixtures):
    root = fixtures / "kitti_raw"
    data = kitti_raw(root)
    assert [r.name for r in data.records] == [f"{DRIVE}/{i:010d}" for i in range(10)] and not data.problems
    assert all(r.left.parts[-3] == "image_02" and r.right.parts[-3] == "image_03" for r in data.records)
    assert data.records[0].extra["calib"].endswith("2011_09_26/calib_cam_to_cam.txt")
    assert len(kitti_raw(root / "2011_09_26")) == len(kitti_raw(root / "2011_09_26" / DRIVE)) == 10
    sample = data[0]
    raw = cv2.imread(str(data.records[0].left))[:, :, ::-1]
    assert tuple(sample.left.shape) == (3, 375, 1242) and not sample.has_disparity
    np.testing.assert_array_equal((sample.left.numpy().transpose(1, 2, 0) * 255).round(), raw)
    with pytest.raises(DataError, match="not a KITTI raw layout"):
        kitti_raw(fixtures / "karlsruhe")
