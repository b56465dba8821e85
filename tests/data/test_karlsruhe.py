"""The Karlsruhe sequences: I1_/I2_ greyscale pairs without ground truth."""

import cv2
import pytest
import torch

from ninet.data.karlsruhe import karlsruhe
from ninet.errors import DataError


def test_pairs_sizes_and_greyscale(fixtures):
    root = fixtures / "karlsruhe"
    data = karlsruhe(root)
    assert len(data) == 56 and not data.problems and data.splits() == {"all": 56}
    assert [r.name for r in data.records[:2]] == ["2010_03_09_drive_0023/000000", "2010_03_09_drive_0023/000002"]
    assert all(r.left.name.startswith("I1_") and r.right.name == "I2_" + r.left.name[3:] for r in data.records)
    assert data.records[0].extra["calib"].endswith("2010_03_09_drive_0023/calib.txt")
    assert len(karlsruhe(root / "2010_03_09_drive_0023")) == 56
    sample = data[3]
    raw = cv2.imread(str(data.records[3].left), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 2 and tuple(sample.left.shape) == (3, 372, 1344)
    assert torch.equal(sample.left[0], sample.left[2]) and torch.equal(sample.left[1], torch.from_numpy(raw / 255.0).float())
    assert not sample.has_disparity and sample.occlusion_source == "none"


def test_a_lone_view_is_named_and_splits_are_checked(fixtures, tmp_path):
    drive = tmp_path / "drive"
    drive.mkdir()
    for name in ("I1_000000.png", "I2_000000.png", "I1_000002.png"):
        (drive / name).write_bytes((fixtures / "karlsruhe/2010_03_09_drive_0023" / name).read_bytes())
    data = karlsruhe(tmp_path)
    assert len(data) == 1 and data.problems == [f"{drive / 'I2_000002.png'}: missing right view of {drive / 'I1_000002.png'}"]
    with pytest.raises(DataError, match="has split"):
        karlsruhe(tmp_path, "train")
    with pytest.raises(DataError, match="not a Karlsruhe sequence folder"):
        karlsruhe(fixtures / "eth3d")
