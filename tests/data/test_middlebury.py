"""Middlebury 2005/2006 scene folders and the MiddEval3 quarter-size trainingQ / testQ, on the real fixtures."""

import json

import cv2
import numpy as np
import pytest
import torch

from ninet import io
from ninet.data.middlebury import middlebury, read_scene_table
from ninet.errors import DataError
from tests.data.photometric import read_pfm_numpy, warp_error


def test_2005_2006_scenes_years_and_sizes(fixtures):
    root = fixtures / "middlebury2005_2006"
    table = json.loads((root / "scenes.json").read_text())
    data = middlebury(root)
    assert len(data) == 26 and not data.problems  # 6 from 2005, 20 from 2006 (the README's list)
    assert {r.name: r.split for r in data.records} == {s: y for y in ("2005", "2006") for s in table[y]}
    assert data.splits() == {"2005": 6, "2006": 20}
    for record in data.records:
        raw = cv2.imread(str(record.left), cv2.IMREAD_UNCHANGED)
        assert record.disparity_scale == 3.0 and record.right_disparity.name == "disp5.png"
        assert 360 <= raw.shape[0] <= 380 and 400 <= raw.shape[1] <= 470  # third size, about 460×370


def test_2005_ground_truth_is_value_over_three_and_zero_is_unknown(fixtures):
    root = fixtures / "middlebury2005_2006"
    data = middlebury(root)
    data.derive_occlusion = True
    art = data[[r.name for r in data.records].index("Art")]
    raw = cv2.imread(str(root / "Art/disp1.png"), cv2.IMREAD_UNCHANGED)
    assert raw[185, 231] == 79  # read by hand: 79 / 3 = 26.33 px
    assert art.disparity[0, 185, 231].item() == pytest.approx(79 / 3)
    torch.testing.assert_close(art.disparity[0], torch.from_numpy((raw / 3.0).astype(np.float32)))
    assert torch.equal(art.valid[0], torch.from_numpy(raw > 0)) and 0 < (raw == 0).sum()
    assert tuple(art.left.shape) == (3, 370, 463)
    # the right view's ground truth (disp5) gives the occlusion mask by the left-right check
    assert art.occlusion_source == "lr-right-gt" and 0.01 < art.occlusion.float().mean() < 0.3


def test_2005_photometric_check(fixtures):
    """The loader's disparity, judged by the pixels: warping the right view by it beats warping by it + 3 px."""
    root = fixtures / "middlebury2005_2006"
    data = middlebury(root)
    art = data[[r.name for r in data.records].index("Art")]
    left, right = (cv2.imread(str(root / "Art" / n)) for n in ("view1.png", "view5.png"))
    disparity, valid = art.disparity[0].numpy(), art.valid[0].numpy()
    assert warp_error(left, right, disparity, valid) < warp_error(left, right, disparity, valid, 3.0)


def test_training_q_ground_truth_mask_and_calib(fixtures):
    root = fixtures / "middlebury2014/MiddEval3/trainingQ"
    data = middlebury(root)
    assert sorted(r.name for r in data.records) == ["ArtL", "Piano", "PianoL", "Playtable", "PlaytableP", "Shelves", "Teddy"]
    assert not data.problems and data.splits() == {"trainingQ": 7}
    by_name = {r.name: i for i, r in enumerate(data.records)}
    # calib.txt as shipped here: "ndisp= 64" with spaces around '='
    assert "ndisp= " in (root / "ArtL/calib.txt").read_text() and data.records[by_name["ArtL"]].extra["ndisp"] == 64
    teddy = data[by_name["Teddy"]]
    gt = read_pfm_numpy(root / "Teddy/disp0GT.pfm")
    mask = cv2.imread(str(root / "Teddy/mask0nocc.png"), cv2.IMREAD_UNCHANGED)
    assert gt[100, 200] == 17.0 and teddy.disparity[0, 100, 200].item() == 17.0
    assert tuple(teddy.left.shape) == (3, 375, 450)
    # inf = unknown, and mask 0 = unknown: neither is valid; 128 = occluded
    expected_valid = np.isfinite(gt) & (gt > 0) & (mask > 0)
    assert torch.equal(teddy.valid[0], torch.from_numpy(expected_valid)) and np.isinf(gt).any()
    assert torch.equal(teddy.disparity[0][teddy.valid[0]], torch.from_numpy(gt[expected_valid]))
    assert teddy.occlusion_source == "dataset" and torch.equal(teddy.occlusion[0], torch.from_numpy(mask == 128))


def test_training_q_photometric_check(fixtures):
    root = fixtures / "middlebury2014/MiddEval3/trainingQ"
    data = middlebury(root)
    teddy = data[[r.name for r in data.records].index("Teddy")]
    left, right = (cv2.imread(str(root / "Teddy" / n)) for n in ("im0.png", "im1.png"))
    disparity, valid = teddy.disparity[0].numpy(), teddy.valid[0].numpy()
    assert warp_error(left, right, disparity, valid) < warp_error(left, right, disparity, valid, 3.0)


def test_test_q_pairs_without_ground_truth(fixtures):
    data = middlebury(fixtures / "middlebury2014/MiddEval3/testQ")
    assert len(data) == 15 and data.splits() == {"testQ": 15}
    assert not data.problems  # no public ground truth: expected, not a problem
    assert all(r.disparity is None and r.extra["ndisp"] for r in data.records)
    sample = data[0]
    assert not sample.has_disparity and not sample.valid.any() and sample.left.shape[0] == 3
    both = middlebury(fixtures / "middlebury2014/MiddEval3")
    assert both.splits() == {"testQ": 15, "trainingQ": 7} and not both.problems


def _scene(folder, seed=0, size=(6, 10)):
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    for name in ("view1.png", "view5.png"):
        io.write_image(folder / name, rng.integers(0, 255, (*size, 3), dtype=np.uint8))
    gt = np.full(size, 12, np.uint8)
    gt[0, 0] = 0
    cv2.imwrite(str(folder / "disp1.png"), gt)


def test_2005_scale_from_the_size_folder_or_a_default_named_as_a_problem(tmp_path):
    _scene(tmp_path / "HalfSize" / "Art")
    data = middlebury(tmp_path / "HalfSize")
    assert not data.problems and data[0].disparity[0, 1, 1].item() == 6.0 and not data[0].valid[0, 0, 0]
    assert data.records[0].right_disparity is None  # no disp5.png here
    _scene(tmp_path / "plain" / "Art")
    data = middlebury(tmp_path / "plain")
    assert data[0].disparity[0, 1, 1].item() == 4.0 and "no scenes.json" in data.problems[0]


@pytest.mark.parametrize(
    "table, words",
    [
        ({"left": "view1.png"}, '"scale" must be a positive number'),
        ({"scale": 0}, '"scale" must be a positive number'),
        ({"scale": 3, "unknown": 255}, '"unknown" must be 0'),
        ({"scale": 3, "left": "../x.png"}, '"left" must be a file name'),
        ({"scale": 3, "2005": "Art"}, '"2005" must list scene names'),
        ([3], "expected a JSON object"),
    ],
)
def test_a_bad_scenes_json_names_itself(tmp_path, table, words):
    (tmp_path / "scenes.json").write_text(json.dumps(table))
    with pytest.raises(DataError) as info:
        read_scene_table(tmp_path / "scenes.json")
    assert str(tmp_path / "scenes.json") in str(info.value) and words in str(info.value)


def test_scenes_json_sets_scale_and_names(tmp_path):
    _scene(tmp_path / "Art")
    (tmp_path / "scenes.json").write_text(json.dumps({"scale": 2, "2005": ["Art"]}))
    data = middlebury(tmp_path)
    assert data.records[0].split == "2005" and data[0].disparity[0, 2, 2].item() == 6.0
