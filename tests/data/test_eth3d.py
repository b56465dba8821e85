"""ETH3D two-view, on the real fixtures (images only) and with ground truth built here."""

import cv2
import numpy as np
import pytest
import torch

from ninet import io
from ninet.data.eth3d import eth3d
from ninet.errors import DataError

SCENES = [f"{s}_{i}{v}" for s in ("delivery_area", "electro") for i in (1, 2, 3) for v in "ls"]
SCENES += ["facade_1s", "forest_1s", "forest_2s", "terrains_1l", "terrains_1s", "terrains_2l", "terrains_2s"]


def test_scenes_without_ground_truth(fixtures):
    data = eth3d(fixtures / "eth3d")
    assert [r.name for r in data.records] == sorted(SCENES) and len(data) == 19
    assert not data.problems and data.splits() == {"training": 19}
    assert len(eth3d(fixtures / "eth3d/two_view_training")) == 19
    sample = data[0]
    raw = cv2.imread(str(data.records[0].left), cv2.IMREAD_UNCHANGED)
    assert not sample.has_disparity and tuple(sample.left.shape) == (3, *raw.shape[:2])
    # greyscale content in 3-channel PNGs: three equal channels
    assert torch.equal(sample.left[0], sample.left[1]) and torch.equal(sample.left[1], sample.left[2])
    with pytest.raises(DataError, match="not an ETH3D two-view layout"):
        eth3d(fixtures / "karlsruhe")


def test_ground_truth_released_apart_is_read(tmp_path):
    scene, gt_dir = tmp_path / "two_view_training" / "toy", tmp_path / "two_view_training_gt" / "toy"
    scene.mkdir(parents=True)
    gt_dir.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for name in ("im0.png", "im1.png"):
        io.write_image(scene / name, rng.integers(0, 255, (6, 10, 3), dtype=np.uint8))
    gt = np.full((6, 10), 4.25, np.float32)
    gt[0, :] = np.inf
    io.write_pfm(gt_dir / "disp0GT.pfm", gt)
    mask = np.full((6, 10), 255, np.uint8)
    mask[2, 3:5] = 0  # ETH3D: 255 = visible, anything else occluded
    cv2.imwrite(str(gt_dir / "mask0nocc.png"), mask)
    (scene / "calib.txt").write_text("cam0=[9 0 5; 0 9 3; 0 0 1]\ncam1=[9 0 5; 0 9 3; 0 0 1]\ndoffs=0\nbaseline=50\nwidth=10\nheight=6\nndisp= 16\n")
    data = eth3d(tmp_path, "training")
    assert data.records[0].extra["ndisp"] == 16 and len(eth3d(tmp_path, "test")) == 0
    sample = data[0]
    assert torch.equal(sample.valid[0], torch.from_numpy(np.isfinite(gt)))
    assert sample.disparity[0, 3, 3].item() == 4.25 and sample.disparity[0, 0, 0].item() == 0
    assert sample.occlusion_source == "dataset" and torch.equal(sample.occlusion[0], torch.from_numpy(mask != 255))
