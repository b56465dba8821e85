import torch

from ninet.models.warp import warp_right_to_left, warped_error


def test_integer_disparity_shifts_with_border_padding():
    right = torch.randn(1, 3, 4, 10, dtype=torch.float64)
    d = torch.full((1, 1, 4, 10), 3.0, dtype=torch.float64)
    out = warp_right_to_left(right, d)
    torch.testing.assert_close(out[..., 3:], right[..., :7])
    torch.testing.assert_close(out[..., :3], right[..., :1].expand(-1, -1, -1, 3))  # border


def test_half_pixel_is_linear_interpolation():
    right = torch.arange(10, dtype=torch.float64).view(1, 1, 1, 10).expand(1, 1, 2, 10).contiguous()
    out = warp_right_to_left(right, torch.full((1, 1, 2, 10), 2.5, dtype=torch.float64))
    torch.testing.assert_close(out[0, 0, 0, 3:], torch.arange(3, 10, dtype=torch.float64) - 2.5)


def test_warped_error_divides_disparity_by_scale():
    left = torch.randn(1, 3, 4, 12, dtype=torch.float64)
    right = torch.zeros_like(left)
    right[..., :-2] = left[..., 2:]  # left(x) = right(x − 2) at scale 1 → full-res disparity 4
    err = warped_error(left, right, torch.full((1, 1, 4, 12), 4.0, dtype=torch.float64), scale=1)
    assert err[..., 2:].abs().max() < 1e-12
