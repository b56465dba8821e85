"""Occlusion ground truth the datasets derive (:mod:`ninet.data.occlusion`): hand-made checks, the
Middlebury v2 masks as a reference, and the source each dataset names."""

import numpy as np
import pytest

from ninet.data.kitti import kitti
from ninet.data.middlebury import middlebury
from ninet.data.occlusion import derived_occlusion, lr_occlusion

T, F = True, False


def test_lr_occlusion_from_the_left_ground_truth_alone():
    # background (d = 1) with a near object (d = 4) at x = 5…7: it lands on x = 1…3 of the right view,
    # where background pixels x = 2…4 (landing on 1…3) are hidden; x = 0 falls off the left edge
    d = np.array([[1.0, 1.0, 1.0, 1.0, 1.0, 4.0, 4.0, 4.0, 1.0, 1.0]])
    ok = np.ones((1, 10), bool)
    assert lr_occlusion(d, ok).astype(int).tolist() == [[1, 0, 1, 1, 1, 0, 0, 0, 0, 0]]
    # a pixel without ground truth occludes nothing (x = 6 would have hidden x = 3) and is never occluded
    ok[0, 6] = False
    assert lr_occlusion(d, ok).astype(int).tolist() == [[1, 0, 1, 0, 1, 0, 0, 0, 0, 0]]
    ok[0, 5:8] = False
    assert lr_occlusion(d, ok).astype(int).tolist() == [[1, 0, 0, 0, 0, 0, 0, 0, 0, 0]]
    # whatever an invalid pixel holds (NaN, inf) never matters
    d[0, 5:8] = [np.nan, np.inf, -np.inf]
    assert lr_occlusion(d, ok).astype(int).tolist() == [[1, 0, 0, 0, 0, 0, 0, 0, 0, 0]]


def test_lr_occlusion_with_right_ground_truth():
    d = np.full((1, 6), 2.0)
    ok = np.ones((1, 6), bool)
    right = np.array([[2.0, 2.0, 5.0, 9.0, 2.0, 2.0]])  # right x = 2 sees something nearer; x = 3 is unknown
    right_ok = np.array([[T, T, T, F, T, T]])
    # left x lands on x − 2: x = 0, 1 off the edge; x = 4 → 2 mismatches (|2 − 5| > 1); x = 5 → 3 has no
    # right ground truth, so the warped left ground truth decides (visible)
    assert lr_occlusion(d, ok, right, right_ok).astype(int).tolist() == [[1, 1, 0, 0, 1, 0]]
    # a right view that is nearer by no more than 1 px still agrees
    assert lr_occlusion(d, ok, np.full((1, 6), 3.0)).astype(int).tolist() == [[1, 1, 0, 0, 0, 0]]


def test_only_a_dense_left_ground_truth_supports_the_check_alone():
    d, ok = np.full((10, 10), 2.0), np.ones((10, 10), bool)
    ok[0] = False  # 90 % dense: just enough
    assert derived_occlusion(d, ok, None)[1] == "lr-left-gt"
    ok[1, 0] = False  # 89 %
    assert derived_occlusion(d, ok, None) is None
    assert derived_occlusion(d, ok, (d, ok))[1] == "lr-right-gt"


def test_lr_occlusion_agrees_with_middlebury_v2_masks(fixtures):
    for scene in ("teddy", "cones"):
        s = middlebury(fixtures / "middlebury2001_2003" / scene)[0]
        inside = (s.valid & s.masks["all"])[0].numpy()
        official = s.occlusion[0].numpy() & inside
        ours = lr_occlusion(s.disparity[0].numpy(), s.valid[0].numpy()) & inside
        iou = (ours & official).sum() / (ours | official).sum()
        assert iou > 0.85, (scene, float(iou))


def test_samples_name_where_their_occlusion_came_from(fixtures):
    data = middlebury(fixtures / "middlebury2001_2003")
    by_name = {r.name: i for i, r in enumerate(data.records)}
    assert data[by_name["teddy"]].occlusion_source == "dataset"  # the v2 masks
    assert data[by_name["barn1"]].occlusion_source == "none"  # no mask: derived only when asked
    data.derive_occlusion = True
    barn1 = data[by_name["barn1"]]
    assert barn1.occlusion_source == "lr-right-gt" and barn1.has_occlusion and barn1.occlusion.any()
    assert not (barn1.occlusion & ~barn1.valid).any()
    k15 = kitti(fixtures / "kitti2015", "kitti2015", "training")
    sources = [k15[i].occlusion_source for i in range(2)]
    assert sources == ["none", "kitti-noc"]  # 000000 has no disp_noc in the fixtures, 000001 has
    noc_spec = kitti(fixtures / "kitti2015", "kitti2015", "training", gt="noc")
    noc = noc_spec[[r.name for r in noc_spec.records].index("kitti2015/000001_10")]
    assert noc.occlusion_source == "kitti-noc" and not noc.occlusion.any()  # every @noc pixel is visible


@pytest.mark.parametrize("derive", [False, True])
def test_a_dataset_occlusion_mask_always_wins(fixtures, derive):
    data = middlebury(fixtures / "middlebury2001_2003" / "tsukuba")
    data.derive_occlusion = derive
    assert data[0].occlusion_source == "dataset"
