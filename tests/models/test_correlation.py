import pytest
import torch

from ninet.errors import ShapeError
from ninet.models.correlation import correlation_1d, shifted_right


def naive_correlation(left, right, levels):
    b, c, h, w = left.shape
    out = torch.zeros(b, levels, h, w, dtype=left.dtype)
    for d in range(levels):
        for y in range(h):
            for x in range(w):
                if x >= d:
                    out[:, d, y, x] = (left[:, :, y, x] * right[:, :, y, x - d]).mean(1)
    return out


@pytest.mark.parametrize("export", [False, True])
@pytest.mark.parametrize("levels", [1, 3, 8, 11])
def test_correlation_equals_loop(levels, export):
    left, right = torch.randn(2, 5, 4, 8, dtype=torch.float64), torch.randn(2, 5, 4, 8, dtype=torch.float64)
    got = correlation_1d(left, right, levels, export=export)
    assert got.shape == (2, levels, 4, 8)
    torch.testing.assert_close(got, naive_correlation(left, right, levels))


def test_zero_where_x_less_than_d():
    left, right = torch.rand(1, 3, 4, 8) + 1, torch.rand(1, 3, 4, 8) + 1
    got = correlation_1d(left, right, 6)
    for d in range(6):
        assert torch.all(got[:, d, :, :d] == 0)
        assert torch.all(got[:, d, :, d:] > 0)


def test_peak_at_true_shift():
    right = torch.nn.functional.normalize(torch.randn(1, 16, 4, 32), dim=1)  # unit vectors: a·a > a·b
    left = torch.zeros_like(right)
    left[..., 5:] = right[..., :-5]  # left(x) = right(x − 5): disparity 5
    volume = correlation_1d(left, right, 10)
    assert torch.all(volume[0, :, :, 10:].argmax(0) == 5)


def test_shape_mismatch_is_named():
    with pytest.raises(ShapeError, match="right"):
        correlation_1d(torch.rand(1, 3, 4, 8), torch.rand(1, 3, 4, 9), 4)


@pytest.mark.parametrize("export", [False, True])
@pytest.mark.parametrize("levels", [1, 4, 9])
def test_shifted_right_reads_x_minus_d(levels, export):
    right = torch.randn(2, 3, 4, 7)
    got = shifted_right(right, levels, export=export)
    assert got.shape == (2, 3, levels, 4, 7)
    for d in range(levels):
        for x in range(7):
            expected = right[..., x - d] if x >= d else torch.zeros(2, 3, 4)
            assert torch.equal(got[:, :, d, :, x], expected)
