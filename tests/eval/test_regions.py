"""Evaluation regions and ground-truth discontinuities (:mod:`ninet.eval.regions`)."""

import pytest
import torch

from ninet.errors import ShapeError
from ninet.eval.regions import disparity_discontinuities, region_masks
from ninet.eval.sums import image_sums

T, F = True, False


def b(rows):
    return torch.tensor(rows, dtype=torch.bool)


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


def test_region_masks_check_shapes():
    with pytest.raises(ShapeError):
        region_masks(torch.ones(2, 3, dtype=torch.bool), occlusion=torch.zeros(3, 2, dtype=torch.bool))
    with pytest.raises(ShapeError):
        region_masks(torch.ones(2, 3))
    with pytest.raises(ShapeError):
        image_sums(torch.zeros(2, 3), torch.zeros(2, 3), {"all": torch.ones(3, 3, dtype=torch.bool)})
