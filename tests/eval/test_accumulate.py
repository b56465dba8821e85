"""Sums added over images and batches (:mod:`ninet.eval.accumulate`): pixel-weighted, exact over the union."""

import math

import pytest
import torch

from ninet.eval.accumulate import MetricAccumulator, RegionAccumulator, summarize
from ninet.eval.regions import region_masks
from ninet.eval.sums import image_sums

#: a 2×3 map: errors 0.5, 2, 3, 5, 4.5, 4 px, with the thresholds' boundary cases
_GT = [[10.0, 20.0, 50.0], [100.0, 80.0, 4.0]]
_PRED = [[10.5, 22.0, 53.0], [105.0, 84.5, 0.0]]


def _map(values, dtype=torch.float32) -> torch.Tensor:
    t = torch.tensor(values, dtype=dtype)
    return t.view(1, 1, *t.shape)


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


def test_invalid_pixels_are_ignored():
    pred = _map([[10.5, 22.0, 53.0], [1000.0, 84.5, 0.0]])
    target = _map([[10.0, 20.0, 50.0], [float("nan"), 80.0, 4.0]])
    valid = _map([[True, True, True], [False, True, True]], torch.bool)
    m = summarize(pred, target, valid)
    assert m["epe"] == pytest.approx((0.5 + 2 + 3 + 4.5 + 4) / 5) and m["pixels"] == 5
    assert m["bad3"] == pytest.approx(100 * 2 / 5) and m["d1"] == pytest.approx(100 * 2 / 5)
    assert all(math.isfinite(v) for v in m.values())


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
