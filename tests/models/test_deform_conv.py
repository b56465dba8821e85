import torch
from torch import nn

from ninet.models.deform_conv import DeformConv2d, deform_conv2d


def test_zero_offsets_unit_masks_equal_conv2d():
    conv = nn.Conv2d(4, 6, 3, 1, 1).double()
    x = torch.randn(2, 4, 7, 9, dtype=torch.float64)
    offset = torch.zeros(2, 18, 7, 9, dtype=torch.float64)
    mask = torch.ones(2, 9, 7, 9, dtype=torch.float64)
    torch.testing.assert_close(deform_conv2d(x, offset, mask, conv.weight, conv.bias), conv(x))


def test_constant_integer_offset_equals_conv_of_shifted_input():
    conv = nn.Conv2d(3, 5, 3, 1, 1, bias=False).double()
    x = torch.randn(1, 3, 8, 10, dtype=torch.float64)
    dy, dx = 2, -1
    offset = torch.zeros(1, 9, 2, 8, 10, dtype=torch.float64)
    offset[:, :, 0], offset[:, :, 1] = dy, dx
    mask = torch.ones(1, 9, 8, 10, dtype=torch.float64)
    got = deform_conv2d(x, offset.view(1, 18, 8, 10), mask, conv.weight)
    # shifted(y, x) = x(y + dy, x + dx), zeros outside
    shifted = torch.zeros_like(x)
    shifted[:, :, : 8 - dy, 1:] = x[:, :, dy:, : 10 - 1]
    # away from the 1-pixel border, where zero padding of the shifted copy differs from sampling x itself
    torch.testing.assert_close(got[..., 1:-1, 1:-1], conv(shifted)[..., 1:-1, 1:-1])


def test_mask_scales_each_tap():
    conv = nn.Conv2d(2, 3, 3, 1, 1, bias=False).double()
    x = torch.randn(1, 2, 5, 5, dtype=torch.float64)
    mask = torch.zeros(1, 9, 5, 5, dtype=torch.float64)
    mask[:, 4] = 1.0  # centre tap only → a 1×1 conv with the centre weights
    got = deform_conv2d(x, torch.zeros(1, 18, 5, 5, dtype=torch.float64), mask, conv.weight)
    expected = nn.functional.conv2d(x, conv.weight[:, :, 1:2, 1:2])
    torch.testing.assert_close(got, expected)


def test_fresh_module_equals_its_plain_conv():
    layer = DeformConv2d(4, 4)
    x = torch.randn(1, 4, 8, 8)
    torch.testing.assert_close(layer(x), layer.conv(x), rtol=1e-5, atol=1e-5)


def test_fractional_offsets_give_gradients_to_offset_conv():
    layer = DeformConv2d(3, 3)
    nn.init.normal_(layer.offset_mask.weight, std=0.1)
    layer(torch.randn(1, 3, 8, 8)).square().sum().backward()
    assert layer.offset_mask.weight.grad.abs().sum() > 0
