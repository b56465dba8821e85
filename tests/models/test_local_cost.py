import pytest
import torch

from ninet.checkpoint import grow_tensor, grows
from ninet.config import NINetConfig
from ninet.errors import ConfigError
from ninet.models.encoder import Features
from ninet.models.local_cost import LocalCost, local_correlation
from tests.models import grown_from, perturbed_checkpoint, shifted_pair


def _naive(left, right, disparity, radius):
    """A loop over pixels: unit-length feature vectors, the right one read by linear interpolation
    between its two neighbouring columns (clamped at the border), one dot product per offset."""
    b, c, h, w = left.shape
    out = torch.zeros(b, 2 * radius + 1, h, w, dtype=torch.float64)
    lu = left.double() / left.double().norm(dim=1, keepdim=True)
    ru = right.double() / right.double().norm(dim=1, keepdim=True)
    for n in range(b):
        for y in range(h):
            for x in range(w):
                for j, k in enumerate(range(-radius, radius + 1)):
                    pos = min(max(x - float(disparity[n, 0, y, x]) - k, 0.0), w - 1.0)
                    x0 = int(pos)
                    x1, t = min(x0 + 1, w - 1), pos - x0
                    sample = (1 - t) * ru[n, :, y, x0] + t * ru[n, :, y, x1]
                    out[n, j, y, x] = float(lu[n, :, y, x] @ sample)
    return out


@pytest.mark.parametrize("fractional", [False, True])
def test_local_correlation_matches_a_pixel_loop(fractional):
    torch.manual_seed(0)
    left, right = torch.randn(2, 5, 4, 9), torch.randn(2, 5, 4, 9)
    disparity = torch.randint(0, 6, (2, 1, 4, 9)).float()
    if fractional:
        disparity = disparity + torch.rand(2, 1, 4, 9)
    out = local_correlation(left, right, disparity, radius=2)
    assert out.shape == (2, 5, 4, 9)
    torch.testing.assert_close(out.double(), _naive(left, right, disparity, 2), atol=1e-5, rtol=0)


def test_the_window_peaks_at_the_true_shift():
    """Right features that are the left ones moved by 3 px: with d = 2 the best offset is k = +1."""
    torch.manual_seed(1)
    left = torch.randn(1, 8, 3, 20)
    right = torch.roll(left, -3, dims=3)  # f_r(x) = f_l(x + 3), so f_l(x) = f_r(x − 3)
    out = local_correlation(left, right, torch.full((1, 1, 3, 20), 2.0), radius=2)
    inner = out[..., 4:17]  # away from the wrapped columns
    assert torch.all(inner.argmax(1) == 3)  # channel 3 is k = +1
    torch.testing.assert_close(inner[:, 3], torch.ones_like(inner[:, 3]))


def test_the_window_trains_the_features_and_not_the_disparity():
    left, right = torch.randn(1, 4, 3, 8, requires_grad=True), torch.randn(1, 4, 3, 8, requires_grad=True)
    disparity = torch.full((1, 1, 3, 8), 1.5, requires_grad=True)
    local_correlation(left, right, disparity, 1).sum().backward()
    assert left.grad.abs().sum() > 0 and right.grad.abs().sum() > 0
    assert disparity.grad is None


def test_each_scale_reads_its_encoder_features():
    torch.manual_seed(2)
    f = lambda: Features(torch.randn(1, 4, 8, 16), torch.randn(1, 6, 4, 8), torch.randn(1, 6, 2, 4))
    left, right = f(), f()
    cost = LocalCost(1)
    d2 = torch.rand(1, 1, 4, 8) * 8
    torch.testing.assert_close(cost(left, right, d2, 2), local_correlation(left.conv2, right.conv2, d2 / 4, 1))
    d1 = torch.rand(1, 1, 8, 16) * 8
    torch.testing.assert_close(cost(left, right, d1, 1), local_correlation(left.conv1, right.conv1, d1 / 2, 1))
    assert cost(left, right, torch.rand(1, 1, 16, 32), 0).shape == (1, 3, 16, 32)
    d3 = torch.rand(1, 1, 2, 4) * 8
    torch.testing.assert_close(cost(left, right, d3, 3), local_correlation(left.conv3, right.conv3, d3 / 8, 1))
    with pytest.raises(ValueError):
        cost(left, right, d2, 4)


def test_radius_is_validated():
    for bad in (-1, 17):
        with pytest.raises(ConfigError, match="local_cost_radius"):
            NINetConfig(local_cost_radius=bad)


def test_grow_tensor_pads_inputs_and_outputs_with_zeros():
    stored = torch.arange(1.0, 5.0).view(2, 2, 1, 1)
    grown = grow_tensor(stored, torch.Size((3, 4, 1, 1)))
    expected = torch.tensor([[1.0, 2.0, 0, 0], [3.0, 4.0, 0, 0], [0, 0, 0, 0]]).view(3, 4, 1, 1)
    assert torch.equal(grown, expected)
    assert grow_tensor(stored, torch.Size((2, 2, 3, 3))) is None  # another kernel size is not a growth
    assert grow_tensor(stored, torch.Size((1, 4, 1, 1))) is None  # nor fewer channels


def test_a_grown_model_starts_as_its_checkpoint_and_reads_the_window(tmp_path):
    model, path = perturbed_checkpoint(tmp_path / "m.safetensors")
    config = model.config.replace(local_cost_radius=2)
    assert grows(model.config, config) and not grows(config, model.config)
    with pytest.raises(ConfigError, match="grows only from 0, this one has 2"):
        grows(config, config.replace(local_cost_radius=3))  # r = 2's k = −2 … 2 would land on k = −3 … 1
    grown = grown_from(path, config, refusal="shape-mismatched")
    left, right = shifted_pair()
    with torch.no_grad():
        # the same up to rounding (a wider convolution may take another oneDNN kernel: bit-equal on
        # AVX-512, not on AVX2)
        torch.testing.assert_close(grown(left, right).disparity, model(left, right).disparity, rtol=1e-4, atol=1e-6)
        for s in ("s2", "s1", "s0"):  # the first layers' new input channels, given weights, change the output
            stage = grown.residual[s].hourglass
            stage.down1[0].weight[:, -5:].normal_(std=0.5)
        assert (model(left, right).disparity - grown(left, right).disparity).abs().max() > 1e-3
