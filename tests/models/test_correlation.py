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


def test_domain_normalise_against_a_hand_computation():
    from ninet.models.correlation import domain_normalise

    torch.manual_seed(0)
    f = torch.randn(2, 5, 4, 6) * 3 + 1
    out = domain_normalise(f)
    # by hand: every channel of every image to zero mean / unit variance over H×W, then each pixel's vector to length √C
    mean = f.mean((2, 3), keepdim=True)
    var = f.var((2, 3), unbiased=False, keepdim=True)
    x = (f - mean) / torch.sqrt(var + 1e-5)
    expected = x / x.norm(dim=1, keepdim=True) * 5**0.5
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)
    # Eq. 1 on it is a cosine: 1 against itself at d = 0, and free of a per-channel gain and offset
    assert torch.allclose(correlation_1d(out, out, 1)[:, 0], torch.ones(2, 4, 6), atol=1e-5)
    gain, offset = torch.rand(1, 5, 1, 1) + 0.5, torch.randn(1, 5, 1, 1)
    torch.testing.assert_close(domain_normalise(f * gain + offset), out, atol=1e-4, rtol=1e-4)


def test_domain_normalised_correlation_adds_no_weights():
    import ninet

    plain = ninet.create_model("arl-ndp", width=0.125)
    domain = ninet.create_model(ninet.get_config("arl-ndp", width=0.125, correlation_norm="domain"))
    assert plain.state_dict().keys() == domain.state_dict().keys()
    domain.load_state_dict(plain.state_dict())
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    with torch.no_grad():
        a, b = plain.eval()(left, right).disparity, domain.eval()(left, right).disparity
    assert a.shape == b.shape == (1, 1, 64, 128) and torch.isfinite(b).all() and not torch.equal(a, b)
