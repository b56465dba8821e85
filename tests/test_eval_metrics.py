import math

import numpy as np
import pytest
import torch

from ninet.errors import ShapeError
from ninet.eval_metrics import (
    ANGLE_BIN_DEG,
    RegionAccumulator,
    d1_outliers,
    disparity_discontinuities,
    finalize,
    histogram_median,
    image_sums,
    lr_occlusion,
    normal_angles,
    region_masks,
)
from ninet.metrics import disparity_errors

T, F = True, False


def b(rows):
    return torch.tensor(rows, dtype=torch.bool)


# -- the hand-made 2×3 map: errors 0.5, 1.5, 2.5 / 3.5, 4.5, 10 px ------------------------------

TARGET = torch.tensor([[10.0, 10.0, 10.0], [10.0, 100.0, 100.0]])
PRED = torch.tensor([[10.5, 11.5, 12.5], [13.5, 104.5, 110.0]])
OCCLUDED = b([[F, F, F], [F, T, T]])
OBJ_MAP = torch.tensor([[0, 0, 0], [1, 2, 0]])


def hand_made():
    valid = torch.ones(2, 3, dtype=torch.bool)
    regions = region_masks(valid, occlusion=OCCLUDED, obj_map=OBJ_MAP)
    return {k: finalize(v) for k, v in image_sums(PRED, TARGET, regions).items()}


def test_all_region_numbers_written_out():
    m = hand_made()["all"]
    # Σ|Δ| = 0.5 + 1.5 + 2.5 + 3.5 + 4.5 + 10 = 22.5 over 6 pixels
    assert m["pixels"] == 6
    assert m["epe"] == pytest.approx(3.75) and m["avgerr"] == m["epe"]
    # Σ Δ² = 0.25 + 2.25 + 6.25 + 12.25 + 20.25 + 100 = 141.25
    assert m["rmse"] == pytest.approx(math.sqrt(141.25 / 6))
    # > 1: five, > 2: four, > 3: three, > 4: two of six
    assert m["bad1"] == pytest.approx(500 / 6) and m["bad2"] == pytest.approx(400 / 6)
    assert m["bad3"] == pytest.approx(50.0) and m["bad4"] == pytest.approx(200 / 6)
    # D1: 3.5 px of 10 (35 %) and 10 px of 100 (10 %) are outliers; 4.5 px of 100 (4.5 %) is not
    assert m["d1"] == pytest.approx(200 / 6)
    assert "normal_mean" not in m


def test_occlusion_and_kitti_object_regions():
    m = hand_made()
    assert list(m) == ["all", "noc", "occ", "fg", "bg", "noc_fg", "noc_bg"]
    # noc: 0.5, 1.5, 2.5, 3.5 → EPE 2, one > 3 px which is also a D1 outlier
    assert (m["noc"]["pixels"], m["noc"]["epe"], m["noc"]["bad3"], m["noc"]["d1"]) == (4, 2.0, 25.0, 25.0)
    # occ: 4.5, 10 → EPE 7.25, RMSE √((20.25 + 100) / 2)
    assert (m["occ"]["pixels"], m["occ"]["epe"], m["occ"]["d1"]) == (2, 7.25, 50.0)
    assert m["occ"]["rmse"] == pytest.approx(math.sqrt(120.25 / 2))
    # fg (obj_map > 0): 3.5, 4.5; bg: 0.5, 1.5, 2.5, 10
    assert (m["fg"]["epe"], m["fg"]["d1"], m["fg"]["bad4"]) == (4.0, 50.0, 50.0)
    assert (m["bg"]["epe"], m["bg"]["d1"]) == (3.625, 25.0)
    assert (m["noc_fg"]["pixels"], m["noc_fg"]["d1"]) == (1, 100.0)
    assert (m["noc_bg"]["pixels"], m["noc_bg"]["d1"], m["noc_bg"]["epe"]) == (3, 0.0, 1.5)


def test_invalid_pixels_and_their_nans_never_count():
    target = TARGET.clone()
    target[0, 0] = float("nan")
    valid = ~torch.isnan(target)
    m = finalize(image_sums(PRED, target, region_masks(valid))["all"])
    assert m["pixels"] == 5 and m["epe"] == pytest.approx(22.0 / 5)


def test_empty_region_is_none_not_nan():
    m = finalize(image_sums(PRED, TARGET, {"occ": torch.zeros(2, 3, dtype=torch.bool)})["occ"])
    assert m["pixels"] == 0 and m["epe"] is None and m["d1"] is None and m["rmse"] is None


def test_sums_match_the_training_metric_on_random_maps():
    g = torch.Generator().manual_seed(3)
    target = torch.rand(40, 50, generator=g) * 90 + 1
    pred = target + torch.randn(40, 50, generator=g) * 4
    valid = torch.rand(40, 50, generator=g) > 0.3
    ours = image_sums(pred, target, {"all": valid})["all"]
    ref = {k: v.item() for k, v in disparity_errors(pred[None, None], target[None, None], valid[None, None]).items()}
    for key in ("count", "bad1", "bad2", "bad3", "bad4", "d1"):
        assert ours[key] == ref[key], key
    assert ours["abs_err_sum"] == pytest.approx(ref["abs_err_sum"], rel=1e-12)
    assert ours["sq_err_sum"] == pytest.approx(ref["sq_err_sum"], rel=1e-12)


# -- KITTI D1, against a literal re-implementation of the devkit ---------------------------------


def devkit_d1(gt: np.ndarray, est: np.ndarray) -> tuple[int, int]:
    """KITTI stereo devkit (evaluate_scene_flow.cpp, disparityErrorsOutlier) written out pixel by pixel:

        float d_gt = D_gt.getDisp(u,v); float d_est = D_ipol.getDisp(u,v);
        bool d_err = fabs(d_gt-d_est)>ABS_THRESH && fabs(d_gt-d_est)/fabs(d_gt)>REL_THRESH;   // 3.0, 0.05 (double)
    over the pixels where D_gt.isValid(u,v) (stored value > 0).
    """
    errors = total = 0
    for v in range(gt.shape[0]):
        for u in range(gt.shape[1]):
            d_gt = np.float32(gt[v, u])
            if not d_gt > 0:
                continue
            d_est = np.float32(est[v, u])
            diff = np.float32(abs(np.float32(d_gt - d_est)))
            ratio = np.float32(diff / np.float32(abs(d_gt)))
            errors += bool(float(diff) > 3.0 and float(ratio) > 0.05)
            total += 1
    return errors, total


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_d1_matches_the_kitti_devkit_on_random_maps(seed):
    rng = np.random.default_rng(seed)
    h, w = 30, 40
    gt = rng.integers(0, 256 * 120, (h, w)).astype(np.float32) / 256  # KITTI PNG: value / 256, 0 = no GT
    gt[rng.random((h, w)) < 0.3] = 0
    est = gt + rng.normal(0, 5, (h, w)).astype(np.float32)
    est = np.where(rng.random((h, w)) < 0.5, np.round(est * 16) / 16, est).astype(np.float32)  # SGBM-like 1/16 px
    tie = rng.random((h, w)) < 0.1  # exact 5 % errors on 80 px and 100 px ground truth
    gt[tie], est[tie] = np.where(rng.random(tie.sum()) < 0.5, 80.0, 100.0), 0
    est[tie] = gt[tie] * 0.95
    errors, total = devkit_d1(gt, est)
    valid = torch.from_numpy(gt > 0)
    sums = image_sums(torch.from_numpy(est), torch.from_numpy(gt), {"all": valid})["all"]
    assert (sums["d1"], sums["count"]) == (errors, total)
    assert errors > 0


def test_d1_tie_at_exactly_five_percent_is_an_outlier_as_in_the_devkit():
    # 4 / 80 rounds to exactly 0.05f = 0.0500000007…, which the devkit compares against 0.05 in double
    pred, gt, ok = torch.tensor([76.0, 77.0, 17.0]), torch.tensor([80.0, 80.0, 20.0]), torch.ones(3, dtype=torch.bool)
    assert d1_outliers(pred, gt, ok).tolist() == [True, False, False]  # 3 px of 80: < 5 %; 3 px of 20: not > 3 px
    assert devkit_d1(gt.numpy()[None], pred.numpy()[None]) == (1, 3)


# -- discontinuities, occlusion ------------------------------------------------------------------


def test_discontinuities_hand_made():
    d = torch.tensor([[1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 5.0]])
    ok = torch.ones(1, 7, dtype=torch.bool)
    # the jump is between x = 2 and x = 3: both marked, then dilated by border_px
    assert disparity_discontinuities(d, ok, border_px=0).int().tolist() == [[0, 0, 1, 1, 0, 0, 0]]
    assert disparity_discontinuities(d, ok, border_px=2).int().tolist() == [[1, 1, 1, 1, 1, 1, 0]]
    # a jump of exactly 1 px is not a discontinuity (strict), nor a jump next to an invalid pixel
    assert not disparity_discontinuities(torch.tensor([[1.0, 2.0, 3.0]]), torch.ones(1, 3, dtype=torch.bool)).any()
    assert not disparity_discontinuities(d, b([[T, T, F, F, T, T, T]]), border_px=1).any()


def test_discontinuities_2d_chebyshev_dilation():
    d = torch.zeros(1, 7, 7)
    d[0, 3:, :] = 10.0  # a horizontal edge between rows 2 and 3
    ok = torch.ones(1, 7, 7, dtype=torch.bool)
    mask = disparity_discontinuities(d, ok, border_px=1)
    assert mask.shape == (1, 7, 7)
    assert mask[0].any(1).int().tolist() == [0, 1, 1, 1, 1, 0, 0]  # rows 2, 3 marked, ±1 row
    assert mask[0, 1:5].all()


def test_lr_occlusion_from_the_left_ground_truth_alone():
    # background (d = 1) with a near object (d = 4) at x = 5…7: it lands on x = 1…3 of the right view,
    # where background pixels x = 2…4 (landing on 1…3) are hidden; x = 0 falls off the left edge
    d = torch.tensor([[1.0, 1.0, 1.0, 1.0, 1.0, 4.0, 4.0, 4.0, 1.0, 1.0]])
    ok = torch.ones(1, 10, dtype=torch.bool)
    assert lr_occlusion(d, ok).int().tolist() == [[1, 0, 1, 1, 1, 0, 0, 0, 0, 0]]
    # a pixel without ground truth occludes nothing (x = 6 would have hidden x = 3) and is never occluded
    ok[0, 6] = False
    assert lr_occlusion(d, ok).int().tolist() == [[1, 0, 1, 0, 1, 0, 0, 0, 0, 0]]
    ok[0, 5:8] = False
    assert lr_occlusion(d, ok).int().tolist() == [[1, 0, 0, 0, 0, 0, 0, 0, 0, 0]]


def test_lr_occlusion_with_right_ground_truth():
    d = torch.tensor([[2.0, 2.0, 2.0, 2.0, 2.0, 2.0]])
    ok = torch.ones(1, 6, dtype=torch.bool)
    right = torch.tensor([[2.0, 2.0, 5.0, 9.0, 2.0, 2.0]])  # right x = 2 sees something nearer; x = 3 is unknown
    right_ok = b([[T, T, T, F, T, T]])
    # left x lands on x − 2: x = 0, 1 off the edge; x = 4 → 2 mismatches (|2 − 5| > 1); x = 5 → 3 has no
    # right ground truth, so the warped left ground truth decides (visible)
    assert lr_occlusion(d, ok, right, right_ok).int().tolist() == [[1, 1, 0, 0, 1, 0]]
    # a right view that is nearer by no more than 1 px still agrees
    assert lr_occlusion(d, ok, torch.full((1, 6), 3.0)).int().tolist() == [[1, 1, 0, 0, 0, 0]]


def test_lr_occlusion_agrees_with_middlebury_v2_masks(fixtures):
    from ninet.data.spec import open_dataset

    for scene in ("teddy", "cones"):
        s = open_dataset(f"middlebury:{fixtures / 'middlebury2001_2003' / scene}", "all")[0]
        inside = s.valid & s.masks["all"]
        official = s.occlusion & inside
        ours = lr_occlusion(s.disparity, s.valid) & inside
        iou = (ours & official).sum() / (ours | official).sum()
        assert iou > 0.85, (scene, float(iou))


def test_region_masks_check_shapes():
    with pytest.raises(ShapeError):
        region_masks(torch.ones(2, 3, dtype=torch.bool), occlusion=torch.zeros(3, 2, dtype=torch.bool))
    with pytest.raises(ShapeError):
        region_masks(torch.ones(2, 3))
    with pytest.raises(ShapeError):
        image_sums(PRED, TARGET, {"all": torch.ones(3, 3, dtype=torch.bool)})


# -- normals -------------------------------------------------------------------------------------


def tilted(degrees: list[float]) -> torch.Tensor:
    """(3, 1, N) unit normals tilted by each angle from +z, in the x–z plane."""
    a = torch.tensor(degrees, dtype=torch.float64).deg2rad()
    return torch.stack((a.sin(), torch.zeros_like(a), a.cos())).view(3, 1, -1).float()


def up(n: int) -> torch.Tensor:
    return torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 1, n).contiguous()


def test_normal_angles_mean_and_median_written_out():
    # angles 0, 30, 60, 90, 45 and a pixel without normal ground truth (180° away, never counted)
    pred = torch.cat((tilted([0, 30, 60, 90, 45]), -up(1)), dim=2)
    assert normal_angles(pred, up(6))[0].tolist() == pytest.approx([0, 30, 60, 90, 45, 180], abs=1e-4)
    d = torch.zeros(1, 6)
    valid, normal_valid = torch.ones(1, 6, dtype=torch.bool), b([[T, T, T, T, T, F]])
    m = finalize(image_sums(d, d, {"all": valid}, pred, up(6), normal_valid)["all"])
    assert m["normal_pixels"] == 5
    assert m["normal_mean"] == pytest.approx(45.0, abs=1e-4)  # (0 + 30 + 60 + 90 + 45) / 5
    assert m["normal_median"] == pytest.approx(45.0, abs=ANGLE_BIN_DEG / 2 + 1e-4)  # the histogram bin's centre


def test_normal_median_of_an_even_count_averages_the_middle_two():
    pred = tilted([10, 20, 30, 40])
    m = finalize(
        image_sums(torch.zeros(1, 4), torch.zeros(1, 4), {"all": torch.ones(1, 4, dtype=torch.bool)}, pred, up(4))[
            "all"
        ]
    )
    assert m["normal_median"] == pytest.approx(25.0, abs=ANGLE_BIN_DEG / 2 + 1e-4)
    assert histogram_median(np.zeros(10, np.int64)) is None


def test_normal_median_accumulates_over_images():
    rng = np.random.default_rng(0)
    acc, everything = RegionAccumulator(), []
    for n in (7, 12, 30):
        angles = rng.uniform(0, 80, n)
        everything += angles.tolist()
        z = torch.zeros(1, n)
        acc.add(image_sums(z, z, {"all": torch.ones(1, n, dtype=torch.bool)}, tilted(angles.tolist()), up(n)))
    m = acc.compute()["all"]
    assert m["normal_median"] == pytest.approx(float(np.median(everything)), abs=ANGLE_BIN_DEG / 2 + 1e-4)
    assert m["normal_mean"] == pytest.approx(float(np.mean(everything)), abs=1e-4)
    assert m["normal_pixels"] == 49


# -- accumulation --------------------------------------------------------------------------------


def test_accumulating_two_images_equals_their_union():
    g = torch.Generator().manual_seed(1)
    pred, target = torch.rand(6, 20, generator=g) * 20, torch.rand(6, 20, generator=g) * 20 + 1
    valid = torch.rand(6, 20, generator=g) > 0.2
    occluded = torch.rand(6, 20, generator=g) > 0.7
    whole = RegionAccumulator()
    whole.add(image_sums(pred, target, region_masks(valid, occluded)))
    halves = RegionAccumulator()
    halves.add(image_sums(pred[:, :8], target[:, :8], region_masks(valid[:, :8], occluded[:, :8])))
    halves.add(image_sums(pred[:, 8:], target[:, 8:], region_masks(valid[:, 8:])))  # no occlusion known here
    halves_m, whole_m = halves.compute(), whole.compute()
    assert halves.images == 2 and list(halves_m) == ["all", "noc", "occ"]
    for key in ("epe", "rmse", "bad1", "bad3", "d1", "pixels"):
        assert halves_m["all"][key] == pytest.approx(whole_m["all"][key]), key
    assert halves_m["occ"]["pixels"] == int((valid[:, :8] & occluded[:, :8]).sum())
