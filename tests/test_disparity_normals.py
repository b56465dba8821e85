import math

import numpy as np
import pytest
import torch

from ninet.disparity_normals import (
    gaussian_smooth,
    gradient_kernels,
    kernel_gain,
    normals_from_disparity,
    surface_normals,
)
from ninet.errors import ConfigError, ShapeError

def plane(a, b, c, h=32, w=48, dtype=torch.float64):
    ys, xs = torch.meshgrid(torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij")
    return (a * xs + b * ys + c).view(1, 1, h, w)


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


PLANES = [(0.3, -0.2, 40.0), (-0.7, 0.45, 100.0), (0.0, 0.0, 5.0), (1.5, 2.0, -3.0)]


@pytest.mark.parametrize("kernel", ["scharr", "sobel"])
@pytest.mark.parametrize("a, b, c", PLANES)
def test_plane_gives_exact_normal(kernel, a, b, c):
    n, ok = normals_from_disparity(plane(a, b, c), kernel=kernel)
    assert n.shape == (1, 3, 32, 48) and ok.shape == (1, 1, 32, 48) and ok.dtype == torch.bool
    assert ok[0, 0, 1:-1, 1:-1].all() and not ok[0, 0, 0].any() and not ok[0, 0, :, -1].any()
    expected = torch.tensor(unit([-a, -b, 1.0])).view(1, 3, 1, 1)
    assert (n - expected)[..., 1:-1, 1:-1].abs().max() < 1e-5
    torch.testing.assert_close(torch.linalg.vector_norm(n, dim=1), torch.ones(1, 32, 48, dtype=torch.float64))


def test_float32_plane_is_exact_too():
    n, _ = normals_from_disparity(plane(0.3, -0.2, 40.0, dtype=torch.float32))
    assert n.dtype == torch.float32
    expected = torch.tensor(unit([-0.3, 0.2, 1.0]), dtype=torch.float32).view(3, 1, 1)
    assert (n[0, :, 1:-1, 1:-1] - expected).abs().max() < 1e-5


@pytest.mark.parametrize("a, b, c", PLANES[:2])
def test_unnormalised_scharr_is_32_times_the_slope(a, b, c):
    n, _ = normals_from_disparity(plane(a, b, c), kernel="scharr", normalised=False)
    expected = torch.tensor(unit([-32 * a, -32 * b, 1.0])).view(1, 3, 1, 1)
    assert (n - expected)[..., 1:-1, 1:-1].abs().max() < 1e-5


def test_unnormalised_sobel_is_8_times_the_slope():
    n, _ = normals_from_disparity(plane(0.3, -0.2, 1.0), kernel="sobel", normalised=False)
    assert (n[0, :, 5, 5].numpy() - unit([-2.4, 1.6, 1.0])).__abs__().max() < 1e-6


def test_hand_computed_3x3():
    d = torch.tensor([[1.0, 2.0, 4.0], [2.0, 3.0, 5.0], [4.0, 6.0, 9.0]], dtype=torch.float64).view(1, 1, 3, 3)
    # Scharr at the centre: g_x = (−3·1 + 3·4) + (−10·2 + 10·5) + (−3·4 + 3·9) = 9 + 30 + 15 = 54
    #                       g_y = (−3·1 − 10·2 − 3·4) + (3·4 + 10·6 + 3·9) = −35 + 99 = 64
    # normalised: (g_x, g_y) = (54/32, 64/32) = (1.6875, 2.0)
    # ‖(−1.6875, −2, 1)‖ = √7.84765625 = 2.8013668538768712
    n, ok = normals_from_disparity(d)
    assert ok[0, 0].tolist() == [[False] * 3, [False, True, False], [False] * 3]
    expected = [-0.6023845101417663, -0.7139371972050563, 0.35696859860252816]
    assert n[0, :, 1, 1].tolist() == pytest.approx(expected, abs=1e-12)
    # unnormalised Scharr: (−54, −64, 1) / 83.74365647617735
    n, _ = normals_from_disparity(d, normalised=False)
    expected = [-0.6448249607462678, -0.7642369905140952, 0.011941202976782738]
    assert n[0, :, 1, 1].tolist() == pytest.approx(expected, abs=1e-12)
    # Sobel: g_x = (−1 + 4) + (−4 + 10) + (−4 + 9) = 14 → 14/8 = 1.75
    #        g_y = (−1 − 4 − 4) + (4 + 12 + 9) = 16 → 16/8 = 2.0; ‖(−1.75, −2, 1)‖ = 2.839454172900137
    n, _ = normals_from_disparity(d, kernel="sobel")
    expected = [-0.6163156344279367, -0.7043607250604991, 0.35218036253024954]
    assert n[0, :, 1, 1].tolist() == pytest.approx(expected, abs=1e-12)
    # invalid pixels report (0, 0, 1)
    assert n[0, :, 0, 0].tolist() == [0.0, 0.0, 1.0]


def test_invalid_pixel_invalidates_exactly_its_3x3_neighbourhood():
    d = plane(0.3, -0.2, 40.0, h=12, w=14)
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[0, 0, 5, 7] = False
    d[0, 0, 5, 7] = float("nan")  # garbage under the mask must not leak
    n, ok = normals_from_disparity(d, valid)
    expected = torch.zeros(12, 14, dtype=torch.bool)
    expected[1:-1, 1:-1] = True
    expected[4:7, 6:9] = False
    assert torch.equal(ok[0, 0], expected)
    assert torch.isfinite(n).all()
    want = torch.tensor(unit([-0.3, 0.2, 1.0])).view(3, 1)
    assert (n[0][:, expected] - want).abs().max() < 1e-10


def test_invalid_values_do_not_change_valid_normals():
    d = plane(-0.4, 0.1, 60.0, h=20, w=20)
    valid = torch.rand(1, 1, 20, 20) > 0.15
    n1, ok1 = normals_from_disparity(d, valid)
    n2, ok2 = normals_from_disparity(torch.where(valid, d, torch.full_like(d, 1e6)), valid)
    assert torch.equal(ok1, ok2) and ok1.any()
    assert torch.equal(n1, n2)


def test_bad_arguments():
    with pytest.raises(ShapeError, match="disparity"):
        normals_from_disparity(torch.zeros(1, 2, 4, 4))
    with pytest.raises(ShapeError, match="valid"):
        normals_from_disparity(torch.zeros(1, 1, 4, 4), torch.ones(1, 1, 4, 5, dtype=torch.bool))
    with pytest.raises(ShapeError, match="valid"):
        normals_from_disparity(torch.zeros(1, 1, 4, 4), torch.ones(1, 1, 4, 4))
    with pytest.raises(ConfigError, match="sobel"):
        gradient_kernels("prewitt")


def test_kernels_are_true_derivatives():
    k = gradient_kernels("scharr", dtype=torch.float64)
    assert k.shape == (2, 1, 3, 3)
    xs = torch.tensor([-1.0, 0.0, 1.0], dtype=torch.float64)
    assert (k[0, 0] * xs).sum().item() == pytest.approx(1.0)  # response to d = x
    assert (k[1, 0] * xs.view(3, 1)).sum().item() == pytest.approx(1.0)  # response to d = y


def test_kernel_gains():
    from ninet.config import AUTHORS_KERNEL_GAIN

    assert kernel_gain("scharr", normalised=False) == AUTHORS_KERNEL_GAIN == 32.0
    assert kernel_gain("sobel", normalised=False) == 8.0 and kernel_gain("scharr") == 1.0
    k = gradient_kernels("scharr", normalised=False)
    assert (gradient_kernels("scharr") * AUTHORS_KERNEL_GAIN - k).abs().max() == 0
    with pytest.raises(ConfigError, match="prewitt"):
        kernel_gain("prewitt")


# ------------------------------------------------------------------ an estimate's normals (surface_normals)


def naive_smooth(d: np.ndarray, sigma: float) -> np.ndarray:
    """Σ w·d / Σ w over the finite pixels of each (2r + 1)² window, indices clamped to the image."""
    r = max(1, math.ceil(3 * sigma))
    g = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    g /= g.sum()
    h, w = d.shape
    out = np.full_like(d, np.nan)
    for y in range(h):
        for x in range(w):
            total = mass = 0.0
            for j in range(-r, r + 1):
                for i in range(-r, r + 1):
                    v = d[min(max(y + j, 0), h - 1), min(max(x + i, 0), w - 1)]
                    if np.isfinite(v):
                        total, mass = total + g[j + r] * g[i + r] * v, mass + g[j + r] * g[i + r]
            if mass > 1e-6:
                out[y, x] = total / mass
    return out


def test_smoothing_equals_a_loop_over_the_finite_pixels_of_each_window():
    rng = np.random.default_rng(0)
    d = rng.uniform(0, 50, (9, 13))
    d[2, 3] = np.nan
    d[6, 10] = np.inf
    d[0, :4] = np.nan
    got = gaussian_smooth(torch.from_numpy(d).view(1, 1, 9, 13), 1.2)[0, 0].numpy()
    np.testing.assert_allclose(got, naive_smooth(d, 1.2), rtol=1e-10, atol=1e-10)
    t = torch.from_numpy(d).view(1, 1, 9, 13)
    assert gaussian_smooth(t, 0.0) is t  # σ = 0: the map as it is


def test_smoothing_keeps_nan_where_the_whole_window_is_empty():
    d = torch.full((1, 1, 12, 12), float("nan"), dtype=torch.float64)
    d[..., :, :2] = 7.0
    s = gaussian_smooth(d, 1.0)  # radius 3: columns ≥ 5 see no finite pixel
    assert torch.isnan(s[..., 5:]).all() and ((s[..., :5] - 7.0).abs() < 1e-12).all()
    n = surface_normals(d, 1.0)
    assert torch.isfinite(n).all() and (n[0, :, :, 6:] == torch.tensor([0.0, 0.0, 1.0], dtype=n.dtype).view(3, 1, 1)).all()


@pytest.mark.parametrize("normalised, gain", [(True, 1.0), (False, 32.0)])
def test_a_plane_keeps_its_normal_through_the_smoothing(normalised, gain):
    a, b = 0.3, -0.2
    n = surface_normals(plane(a, b, 40.0, h=40, w=48), sigma=2.0, normalised=normalised)
    inner = n[0, :, 8:-8, 8:-8].reshape(3, -1)  # beyond the radius (6) the replicated border is out of reach
    assert (inner - torch.tensor(unit([-gain * a, -gain * b, 1.0])).view(3, 1)).abs().max() < 1e-9
    torch.testing.assert_close(torch.linalg.vector_norm(n, dim=1), torch.ones(1, 40, 48, dtype=torch.float64))
    assert (n[:, 2] > 0).all()  # the border too: replicated, not (0, 0, 1)


def test_smoothing_is_what_makes_a_noisy_estimate_follow_its_plane():
    """A plane with 0.2 px of matching noise: at the display gain (32) its raw normals scatter by tens of
    degrees; σ = 5 brings them within a few degrees of the plane's."""
    torch.manual_seed(0)
    a, b = 0.05, 0.02
    d = plane(a, b, 30.0, h=96, w=96) + 0.2 * torch.randn(1, 1, 96, 96, dtype=torch.float64)
    want = torch.tensor(unit([-32 * a, -32 * b, 1.0])).view(3, 1)

    def median_angle(n):
        cos = (n[0, :, 16:-16, 16:-16].reshape(3, -1) * want).sum(0).clamp(-1, 1)
        return float(torch.rad2deg(torch.acos(cos)).median())

    raw, smooth = median_angle(surface_normals(d, 0.0, normalised=False)), median_angle(surface_normals(d, 5.0, normalised=False))
    assert raw > 30 and smooth < 3, (raw, smooth)


@pytest.mark.parametrize("sigma", [-1.0, float("nan"), float("inf")])
def test_a_bad_sigma_is_refused(sigma):
    with pytest.raises(ConfigError, match="sigma"):
        gaussian_smooth(torch.zeros(1, 1, 4, 4), sigma)
