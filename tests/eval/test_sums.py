"""The one kernel (:mod:`ninet.eval.sums`) against hand-made maps, a NumPy reference and a literal KITTI devkit rule."""

import math

import numpy as np
import pytest
import torch

from ninet.errors import ShapeError
from ninet.eval.regions import region_masks
from ninet.eval.sums import d1_outliers, disparity_errors, finalize, image_sums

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
    assert m["epe"] == pytest.approx(3.75) and "avgerr" not in m  # Middlebury's avgerr is the EPE: reported once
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


def numpy_sums(pred: np.ndarray, target: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """The sums written out in NumPy (float64 errors of float32 inputs; D1 as the devkit: float ratio vs double 0.05)."""
    p, t = pred[valid].astype(np.float32), target[valid].astype(np.float32)
    err = np.abs(p - t)
    ratio = (err / np.abs(t)).astype(np.float64)
    return {
        "count": int(valid.sum()), "abs_err_sum": float(err.astype(np.float64).sum()),
        "sq_err_sum": float((err.astype(np.float64) ** 2).sum()),
        **{f"bad{tau}": int((err > tau).sum()) for tau in (1, 2, 3, 4)},
        "d1": int(((err > 3.0) & (ratio > 0.05)).sum()),
    }  # fmt: skip


def test_sums_match_a_numpy_reference_on_random_maps():
    g = torch.Generator().manual_seed(3)
    target = torch.rand(40, 50, generator=g) * 90 + 1
    pred = target + torch.randn(40, 50, generator=g) * 4
    valid = torch.rand(40, 50, generator=g) > 0.3
    ref = numpy_sums(pred.numpy(), target.numpy(), valid.numpy())
    for ours in (image_sums(pred, target, {"all": valid})["all"],
                 {k: v.item() for k, v in disparity_errors(pred[None, None], target[None, None], valid[None, None]).items()}):  # fmt: skip
        for key in ("count", "bad1", "bad2", "bad3", "bad4", "d1"):
            assert ours[key] == ref[key], key
        assert ours["abs_err_sum"] == pytest.approx(ref["abs_err_sum"], rel=1e-12)
        assert ours["sq_err_sum"] == pytest.approx(ref["sq_err_sum"], rel=1e-12)


# -- per-image sums of a batch (training validation) ----------------------------------------------

#: a 2×3 map: errors 0.5, 2, 3, 5, 4.5, 4 px, with the thresholds' boundary cases
_GT = [[10.0, 20.0, 50.0], [100.0, 80.0, 4.0]]
_PRED = [[10.5, 22.0, 53.0], [105.0, 84.5, 0.0]]


def _map(values, dtype=torch.float32) -> torch.Tensor:
    t = torch.tensor(values, dtype=dtype)
    return t.view(1, 1, *t.shape)


def test_disparity_errors_are_per_image_sums():
    pred = torch.cat([_map(_PRED), _map(_GT)])  # the second image is perfect
    target = torch.cat([_map(_GT), _map(_GT)])
    e = disparity_errors(pred, target, torch.ones(2, 1, 2, 3, dtype=torch.bool))
    assert e.keys() == {"count", "abs_err_sum", "sq_err_sum", "bad1", "bad2", "bad3", "bad4", "d1"}
    assert all(v.shape == (2,) for v in e.values())
    assert e["count"].tolist() == [6, 6]
    assert e["abs_err_sum"].tolist() == [19.0, 0.0] and e["sq_err_sum"].tolist() == [74.5, 0.0]
    assert [e[k].tolist() for k in ("bad1", "bad2", "bad3", "bad4", "d1")] == [[5, 0], [4, 0], [3, 0], [2, 0], [3, 0]]
    assert e["count"].dtype == torch.int64 and e["abs_err_sum"].dtype == torch.float64


def test_shapes_are_checked():
    with pytest.raises(ShapeError, match="target"):
        disparity_errors(torch.zeros(1, 1, 2, 3), torch.zeros(1, 1, 3, 2), torch.ones(1, 1, 2, 3, dtype=torch.bool))
    with pytest.raises(ShapeError, match="bool"):
        disparity_errors(torch.zeros(1, 1, 2, 3), torch.zeros(1, 1, 2, 3), torch.ones(1, 1, 2, 3))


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


def _kitti_devkit_d1(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> int:
    """Literally the KITTI 2015 devkit: float errors, ``d_err > ABS_THRESH && d_err / d_mag > REL_THRESH`` with the
    thresholds ``#define``d as double literals (3.0, 0.05), so the float ratio is compared in double."""
    d_err = np.abs(gt.astype(np.float32) - pred.astype(np.float32))
    d_mag = np.abs(gt.astype(np.float32))
    with np.errstate(divide="ignore", invalid="ignore"):
        outlier = (d_err > 3.0) & ((d_err / d_mag).astype(np.float64) > 0.05)
    return int((outlier & valid).sum())


def test_d1_matches_the_kitti_devkit_rule_on_random_maps():
    rng = np.random.default_rng(0)
    gt = rng.uniform(0.5, 120.0, (3, 1, 40, 50)).astype(np.float32)
    pred = (gt + rng.normal(0.0, 4.0, gt.shape)).astype(np.float32)
    # the boundaries: exactly 3 px (at 20 px: 15 %), exactly 5 % (5 px at 100, 6 px at 120), and just above
    gt[0, 0, 0, :6] = [20.0, 100.0, 120.0, 20.0, 100.0, 100.0]
    pred[0, 0, 0, :6] = [23.0, 105.0, 114.0, 23.5, 105.5, 94.5]
    valid = rng.random(gt.shape) > 0.2
    valid[0, 0, 0, :6] = True
    e = disparity_errors(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(valid))
    for b in range(3):
        assert e["d1"][b].item() == _kitti_devkit_d1(pred[b], gt[b], valid[b])
    boundary = disparity_errors(
        torch.from_numpy(pred[:1, :, :1, :6]),
        torch.from_numpy(gt[:1, :, :1, :6]),
        torch.ones(1, 1, 1, 6, dtype=torch.bool),
    )
    assert (
        boundary["d1"].item()
        == 5  # all but the exactly-3-px one: a float 5 % ratio exceeds the devkit's double 0.05
        == _kitti_devkit_d1(pred[:1, :, :1, :6], gt[:1, :, :1, :6], np.ones((1, 1, 1, 6), bool))
    )
    assert boundary["bad3"].item() == 5  # all but the exactly-3-px one
