"""Non-finite and huge values at the samplers and the normal normalisation (issue 8, NaN containment).

References are independent: a sample far outside the image is 0 under zero padding (the
textbook bilinear formula in test_propagation), so a tap pushed outside contributes nothing; a
deformable convolution whose every tap is outside returns its bias.
"""

from __future__ import annotations

import pytest
import torch
from torch import nn

from ninet.models.deform_conv import deform_conv2d
from ninet.models.normal_net import unit
from ninet.models.propagation import propagate, sample_neighbours
from ninet.models.warp import warp_right_to_left
from tests.models.test_propagation import naive_propagate

BAD = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf"), "huge": 1e30, "-huge": -1e30}


@pytest.mark.parametrize("bad", list(BAD))
def test_deform_conv_with_every_tap_outside_returns_the_bias(bad):
    conv = nn.Conv2d(3, 4, 3, 1, 1).double()
    x = torch.randn(2, 3, 5, 6, dtype=torch.float64, requires_grad=True)
    offset = torch.full((2, 18, 5, 6), BAD[bad], dtype=torch.float64, requires_grad=True)
    mask = torch.ones(2, 9, 5, 6, dtype=torch.float64)
    y = deform_conv2d(x, offset, mask, conv.weight, conv.bias)
    torch.testing.assert_close(y, conv.bias.view(1, -1, 1, 1).expand_as(y))
    y.sum().backward()
    assert torch.isfinite(x.grad).all() and torch.isfinite(offset.grad).all() and torch.isfinite(conv.weight.grad).all()


def test_deform_conv_one_bad_tap_equals_the_conv_without_that_tap():
    conv = nn.Conv2d(2, 3, 3, 1, 1, bias=False).double()
    x = torch.randn(1, 2, 6, 7, dtype=torch.float64)
    offset = torch.zeros(1, 9, 2, 6, 7, dtype=torch.float64)
    offset[:, 0] = float("nan")  # the top-left tap at every pixel
    mask = torch.ones(1, 9, 6, 7, dtype=torch.float64)
    got = deform_conv2d(x, offset.view(1, 18, 6, 7), mask, conv.weight)
    weight = conv.weight.detach().clone()
    weight[:, :, 0, 0] = 0
    torch.testing.assert_close(got, nn.functional.conv2d(x, weight, padding=1))


@pytest.mark.parametrize("bad", list(BAD))
def test_propagation_with_bad_offsets_matches_the_per_pixel_loop(bad):
    torch.manual_seed(0)
    h, w = 4, 5
    d = torch.rand(1, 1, h, w, dtype=torch.float64) * 10
    c = torch.rand(1, 1, h, w, dtype=torch.float64)
    a = torch.randn(1, 8, h, w, dtype=torch.float64)
    off = torch.randn(1, 8, 2, h, w, dtype=torch.float64)
    off[:, ::3] = BAD[bad]  # neighbours 0, 3, 6 sample outside the image: they read 0 (the loop's bilinear_zero)
    got = propagate(d, c, a, off)
    assert torch.isfinite(got).all()
    reference_off = off[0].clone()
    reference_off[::3] = 1e6  # outside, finite: what the textbook loop can evaluate
    torch.testing.assert_close(got[0, 0], naive_propagate(d[0, 0], c[0, 0], a[0], reference_off))


def test_neighbour_sampling_gradients_stay_finite_with_nan_offsets():
    maps = torch.randn(1, 2, 4, 4, dtype=torch.float64, requires_grad=True)
    off = torch.full((1, 8, 2, 4, 4), float("nan"), dtype=torch.float64, requires_grad=True)
    sampled = sample_neighbours(maps, off)
    assert torch.equal(sampled, torch.zeros_like(sampled))
    sampled.sum().backward()
    assert torch.isfinite(maps.grad).all() and torch.isfinite(off.grad).all()


@pytest.mark.parametrize("bad", list(BAD))
def test_warp_with_a_bad_disparity_is_finite(bad):
    right = torch.randn(1, 3, 4, 6, dtype=torch.float64)
    disparity = torch.full((1, 1, 4, 6), 1.0, dtype=torch.float64)
    disparity[..., 2] = BAD[bad]
    warped = warp_right_to_left(right, disparity)
    assert torch.isfinite(warped).all()
    # border padding: far to either side reads the border column
    if bad in ("inf", "huge"):  # x − d → −∞: the left border
        torch.testing.assert_close(warped[..., 2], right[..., 0])
    if bad in ("-inf", "-huge"):
        torch.testing.assert_close(warped[..., 2], right[..., -1])


def test_unit_normals_of_zero_vectors_are_finite_with_finite_gradients():
    n = torch.zeros(1, 3, 2, 2, dtype=torch.float64, requires_grad=True)
    with torch.no_grad():
        n[0, :, 0, 0] = torch.tensor([0.0, 3.0, 4.0])
    u = unit(n)
    assert torch.isfinite(u).all()
    torch.testing.assert_close(u[0, :, 0, 0], torch.tensor([0.0, 0.6, 0.8], dtype=torch.float64))
    assert torch.equal(u[0, :, 1, 1], torch.zeros(3, dtype=torch.float64))
    (u * torch.randn_like(u)).sum().backward()
    assert torch.isfinite(n.grad).all()
