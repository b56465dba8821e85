"""The §13 disparity metrics against hand-made maps and a literal KITTI devkit rule."""

import math

import numpy as np
import pytest
import torch

from ninet.errors import ShapeError
from ninet.metrics import MetricAccumulator, disparity_errors, summarize

#: a 2×3 map: errors 0.5, 2, 3, 5, 4.5, 4 px, with the thresholds' boundary cases
_GT = [[10.0, 20.0, 50.0], [100.0, 80.0, 4.0]]
_PRED = [[10.5, 22.0, 53.0], [105.0, 84.5, 0.0]]


def _map(values, dtype=torch.float32) -> torch.Tensor:
    t = torch.tensor(values, dtype=dtype)
    return t.view(1, 1, *t.shape)


def _kitti_devkit_d1(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray) -> int:
    """Literally the KITTI 2015 devkit: float errors, ``d_err > ABS_THRESH && d_err / d_mag > REL_THRESH`` with the
    thresholds ``#define``d as double literals (3.0, 0.05), so the float ratio is compared in double."""
    d_err = np.abs(gt.astype(np.float32) - pred.astype(np.float32))
    d_mag = np.abs(gt.astype(np.float32))
    with np.errstate(divide="ignore", invalid="ignore"):
        outlier = (d_err > 3.0) & ((d_err / d_mag).astype(np.float64) > 0.05)
    return int((outlier & valid).sum())


def test_hand_made_map():
    m = summarize(_map(_PRED), _map(_GT), torch.ones(1, 1, 2, 3, dtype=torch.bool))
    assert m["epe"] == pytest.approx((0.5 + 2 + 3 + 5 + 4.5 + 4) / 6)  # 19 / 6
    assert m["rmse"] == pytest.approx(math.sqrt((0.25 + 4 + 9 + 25 + 20.25 + 16) / 6))
    assert m["bad1"] == pytest.approx(100 * 5 / 6)  # all but 0.5
    assert m["bad2"] == pytest.approx(100 * 4 / 6)  # exactly 2 px is not > 2
    assert m["bad3"] == pytest.approx(100 * 3 / 6)  # exactly 3 px is not > 3
    assert m["bad4"] == pytest.approx(100 * 2 / 6)  # exactly 4 px is not > 4
    # D1: 5 px at 100 is 0.05 in float, which the devkit's double 0.05 counts as >; 4.5 px at 80 is 5.6 %;
    # 4 px at 4 is 100 %; 3 px at 50: not > 3
    assert m["d1"] == pytest.approx(100 * 3 / 6)
    assert m["pixels"] == 6 and m["images"] == 1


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


def test_invalid_pixels_are_ignored():
    pred = _map([[10.5, 22.0, 53.0], [1000.0, 84.5, 0.0]])
    target = _map([[10.0, 20.0, 50.0], [float("nan"), 80.0, 4.0]])
    valid = _map([[True, True, True], [False, True, True]], torch.bool)
    m = summarize(pred, target, valid)
    assert m["epe"] == pytest.approx((0.5 + 2 + 3 + 4.5 + 4) / 5) and m["pixels"] == 5
    assert m["bad3"] == pytest.approx(100 * 2 / 5) and m["d1"] == pytest.approx(100 * 2 / 5)
    assert all(math.isfinite(v) for v in m.values())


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


def test_accumulating_two_batches_equals_one_batch_of_both():
    a = (torch.rand(2, 1, 8, 9) * 50, torch.rand(2, 1, 8, 9) * 50, torch.rand(2, 1, 8, 9) > 0.3)
    b = (torch.rand(3, 1, 8, 9) * 50, torch.rand(3, 1, 8, 9) * 50, torch.rand(3, 1, 8, 9) > 0.6)
    acc = MetricAccumulator()
    acc.update(*a)
    acc.update(*b)
    together = summarize(*(torch.cat(pair) for pair in zip(a, b)))
    separate = acc.compute()
    assert separate.keys() == together.keys()
    for key, value in together.items():
        assert separate[key] == pytest.approx(value, rel=1e-12), key
    assert separate["images"] == 5 and separate["pixels"] == int(a[2].sum() + b[2].sum())


def test_accumulation_is_pixel_weighted():
    acc = MetricAccumulator()
    acc.update(torch.full((1, 1, 1, 1), 11.0), torch.full((1, 1, 1, 1), 10.0), torch.ones(1, 1, 1, 1, dtype=torch.bool))
    acc.update(torch.full((1, 1, 1, 3), 10.0), torch.full((1, 1, 1, 3), 10.0), torch.ones(1, 1, 1, 3, dtype=torch.bool))
    assert acc.compute()["epe"] == pytest.approx(1 / 4)  # not the mean of per-image EPEs (1/2)


def test_empty_accumulator_has_no_nans():
    acc = MetricAccumulator()
    assert acc.compute() == {
        "epe": None, "rmse": None, "bad1": None, "bad2": None, "bad3": None, "bad4": None, "d1": None,
        "pixels": 0, "images": 0,
    }  # fmt: skip
    acc.update(
        torch.ones(2, 1, 3, 3), torch.full((2, 1, 3, 3), float("nan")), torch.zeros(2, 1, 3, 3, dtype=torch.bool)
    )
    m = acc.compute()
    assert m["epe"] is None and m["d1"] is None and m["pixels"] == 0 and m["images"] == 2
    acc.reset()
    assert acc.compute()["images"] == 0


def test_shapes_are_checked():
    with pytest.raises(ShapeError, match="target"):
        disparity_errors(torch.zeros(1, 1, 2, 3), torch.zeros(1, 1, 3, 2), torch.ones(1, 1, 2, 3, dtype=torch.bool))
    with pytest.raises(ShapeError, match="bool"):
        disparity_errors(torch.zeros(1, 1, 2, 3), torch.zeros(1, 1, 2, 3), torch.ones(1, 1, 2, 3))
