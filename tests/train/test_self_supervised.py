"""The photometric and smoothness losses against hand computations and naive loops."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ninet.models.output import StereoOutput
from ninet.train.losses import LossWeights, NINetLoss
from ninet.train.self_supervised import (
    PHOTOMETRIC_ALPHA,
    SSIM_C1,
    SSIM_C2,
    occluded_by_prediction,
    photometric_error,
    photometric_loss,
    smoothness_loss,
    ssim,
    visible,
)


def naive_ssim(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """SSIM of two (H, W) images over reflect-padded 3×3 windows, pixel by pixel."""
    px, py = np.pad(x, 1, mode="reflect"), np.pad(y, 1, mode="reflect")
    out = np.zeros_like(x)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            a, b = px[i : i + 3, j : j + 3].ravel(), py[i : i + 3, j : j + 3].ravel()
            ma, mb = a.mean(), b.mean()
            va, vb, cov = ((a - ma) ** 2).mean(), ((b - mb) ** 2).mean(), ((a - ma) * (b - mb)).mean()
            out[i, j] = (2 * ma * mb + SSIM_C1) * (2 * cov + SSIM_C2) / ((ma**2 + mb**2 + SSIM_C1) * (va + vb + SSIM_C2))
    return out


def test_ssim_matches_a_naive_window_loop():
    rng = np.random.default_rng(3)
    x, y = rng.random((5, 7)), rng.random((5, 7))
    got = ssim(torch.from_numpy(x)[None, None], torch.from_numpy(y)[None, None])[0, 0].double().numpy()
    np.testing.assert_allclose(got, naive_ssim(x, y), atol=1e-5)
    same = torch.rand(1, 3, 6, 6)
    torch.testing.assert_close(ssim(same, same), torch.ones(1, 3, 6, 6), atol=1e-5, rtol=0)


def test_occlusion_matches_a_naive_pairwise_check():
    rng = np.random.default_rng(7)
    for _ in range(10):
        d = rng.uniform(0, 6, size=(3, 12)).astype(np.float32)
        d[:, rng.integers(0, 12, 3)] += 5.0  # a few near pixels that hide what lies left of them
        want = np.zeros_like(d, dtype=bool)
        for y in range(d.shape[0]):
            for x in range(d.shape[1]):
                want[y, x] = any(xp - d[y, xp] < x - d[y, x] for xp in range(x + 1, d.shape[1]))
        got = occluded_by_prediction(torch.from_numpy(d)[None, None])[0, 0].numpy()
        np.testing.assert_array_equal(got, want)


def test_visible_excludes_pixels_that_land_outside_the_right_image():
    d = torch.full((1, 1, 2, 8), 3.0)  # x − 3 < 0 for x = 0, 1, 2; a constant disparity hides nothing
    want = torch.tensor([False] * 3 + [True] * 5).expand(1, 1, 2, 8)
    torch.testing.assert_close(visible(d), want)


def test_photometric_error_of_constant_images_by_hand():
    left, right = torch.full((1, 3, 4, 5), 0.6), torch.full((1, 3, 4, 5), 0.4)
    s = (2 * 0.6 * 0.4 + SSIM_C1) / (0.6**2 + 0.4**2 + SSIM_C1)  # σ = 0: the structure factor is C2/C2
    want = PHOTOMETRIC_ALPHA * (1 - s) / 2 + (1 - PHOTOMETRIC_ALPHA) * 0.2
    got = photometric_error(left, right, torch.zeros(1, 1, 4, 5))
    torch.testing.assert_close(got, torch.full((1, 1, 4, 5), want), atol=1e-6, rtol=0)
    assert photometric_loss(left, right, torch.zeros(1, 1, 4, 5)).item() == pytest.approx(want, abs=1e-6)


def test_photometric_loss_is_zero_at_the_true_disparity_and_larger_elsewhere():
    g = torch.Generator().manual_seed(0)
    scene = torch.rand(1, 3, 12, 44, generator=g)
    left, right = scene[..., :40], scene[..., 4:]  # right(x') = scene(x' + 4), so left(x) = right(x − 4): d = 4
    true = torch.full((1, 1, 12, 40), 4.0)
    # exact wherever the 3×3 window stays clear of x < 4 (there x − d leaves the right image)
    assert photometric_error(left, right, true)[..., 5:].max().item() < 1e-5
    for wrong in (3.0, 3.5, 5.0):
        assert photometric_loss(left, right, torch.full_like(true, wrong)) > 10 * photometric_loss(left, right, true)


def test_photometric_gradient_points_to_the_true_disparity():
    g = torch.Generator().manual_seed(1)
    scene = torch.nn.functional.avg_pool2d(torch.rand(1, 3, 16, 52, generator=g), 3, 1, 1)  # smooth: a wide basin
    left, right = scene[..., :48], scene[..., 4:]
    d = torch.full((1, 1, 16, 48), 4.4, requires_grad=True)
    photometric_loss(left, right, d).backward()
    assert d.grad.sum().item() > 0  # descending lowers d towards 4


def test_photometric_loss_under_bf16_autocast_matches_float32():
    g = torch.Generator().manual_seed(2)
    left, right = torch.rand(1, 3, 10, 30, generator=g), torch.rand(1, 3, 10, 30, generator=g)
    d = torch.rand(1, 1, 10, 30, generator=g) * 4
    want = photometric_loss(left, right, d)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = photometric_loss(left.bfloat16(), right.bfloat16(), d.bfloat16())
    assert got.dtype == torch.float32 and math.isfinite(got.item())
    assert abs(got.item() - want.item()) < 0.01 * want.item()


def test_smoothness_by_hand():
    d = torch.tensor([[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0]]).view(1, 1, 2, 4)  # mean 2.5
    flat = torch.full((1, 3, 2, 4), 0.5)
    assert smoothness_loss(d, flat).item() == pytest.approx(1 / 2.5, rel=1e-6)  # |∂x d*| = 0.4, ∂y = 0
    edge = flat.clone()
    edge[..., 2:] = 1.0  # an image edge between columns 1 and 2 (|∂x I| = 0.5) relaxes that step
    assert smoothness_loss(d, edge).item() == pytest.approx(0.4 * (2 + math.exp(-0.5)) / 3, rel=1e-6)
    assert smoothness_loss(torch.full((1, 1, 3, 3), 7.0), torch.full((1, 3, 3, 3), 0.5)).item() == 0.0


def test_the_training_loss_adds_the_weighted_terms_only_when_asked():
    g = torch.Generator().manual_seed(4)
    left, right = torch.rand(1, 3, 16, 16, generator=g), torch.rand(1, 3, 16, 16, generator=g)
    gt = torch.full((1, 1, 16, 16), 3.0)
    batch = SimpleNamespace(left=left, right=right, disparity=gt, valid=gt > 0)
    pyramid = [torch.full((1, 1, 16 >> s, 16 >> s), 3.5) for s in range(4)]
    output = StereoOutput(disparity=pyramid[0], disparities=pyramid)
    plain = NINetLoss()(output, batch)
    assert "photometric" not in plain.terms and "smoothness" not in plain.terms
    both = NINetLoss(LossWeights(photometric=2.0, smoothness=0.5))(output, batch)
    want_ph = 2.0 * photometric_loss(left, right, pyramid[0]).item()
    assert both.terms["photometric"] == pytest.approx(want_ph, rel=1e-6)
    assert both.terms["smoothness"] == 0.0  # a constant disparity is smooth
    assert both.total.item() == pytest.approx(plain.total.item() + want_ph, rel=1e-6)
