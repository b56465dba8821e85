import numpy as np
import pytest
import torch

from ninet.data.normals import (
    downsample_disparity,
    gradient_kernels,
    kernel_gain,
    normal_pyramid,
    normals_from_disparity,
    normals_from_disparity_np,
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


def test_pyramid_same_plane_normal_at_every_scale():
    a, b, c = 0.35, -0.15, 80.0
    levels = normal_pyramid(plane(a, b, c, h=64, w=96), scales=4)
    assert [tuple(n.shape[-2:]) for n, _ in levels] == [(64, 96), (32, 48), (16, 24), (8, 12)]
    expected = torch.tensor(unit([-a, -b, 1.0])).view(1, 3, 1, 1)
    for n, ok in levels:
        assert ok[..., 1:-1, 1:-1].all()
        assert (n - expected)[..., 1:-1, 1:-1].abs().max() < 1e-5
    for n, ok in normal_pyramid(plane(a, b, c, h=64, w=96), scales=4, kernel="sobel"):
        assert (n - expected)[..., 1:-1, 1:-1].abs().max() < 1e-5


def test_downsample_is_valid_aware_and_keeps_values():
    d = torch.arange(16, dtype=torch.float64).view(1, 1, 4, 4)
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[0, 0, 0, 0] = False
    d_s, v_s = downsample_disparity(d, valid, 2)
    # block (0, 0) holds 0, 1, 4, 5 with 0 invalid: mean of the valid ones, block invalid
    assert d_s[0, 0].tolist() == [[10 / 3, 4.5], [10.5, 12.5]]
    assert v_s[0, 0].tolist() == [[False, True], [True, True]]
    d_s, v_s = downsample_disparity(d, None, 4)
    assert d_s.item() == 7.5 and v_s.item()


def test_pyramid_invalid_block_propagates():
    d = plane(0.2, 0.1, 30.0, h=32, w=32)
    valid = torch.ones_like(d, dtype=torch.bool)
    valid[0, 0, 16, 16] = False
    levels = normal_pyramid(d, valid, scales=4)
    for s, (_, ok) in enumerate(levels):
        i = 16 >> s
        size = 32 >> s
        expected = torch.zeros(size, size, dtype=torch.bool)
        expected[1:-1, 1:-1] = True
        expected[i - 1 : i + 2, i - 1 : i + 2] = False  # the block holding (16, 16) and its neighbours
        assert torch.equal(ok[0, 0], expected)


def test_numpy_wrapper():
    ys, xs = np.mgrid[0:10, 0:12].astype(np.float32)
    d = 0.25 * xs - 0.5 * ys + 20
    valid = np.ones(d.shape, bool)
    valid[0, 0] = False
    n, ok = normals_from_disparity_np(d, valid)
    assert n.shape == (10, 12, 3) and n.dtype == np.float32 and ok.shape == (10, 12) and ok.dtype == bool
    assert not ok[1, 1] and ok[2, 2] and ok.sum() == 8 * 10 - 1
    assert np.abs(n[ok] - unit([-0.25, 0.5, 1.0])).max() < 1e-6
    n, ok = normals_from_disparity_np(d)
    assert ok.sum() == 80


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


# ------------------------------------------------------------------ the kernel the network learns (issue 16)


@pytest.mark.parametrize("a, b, c", PLANES[:2])
def test_plane_targets_follow_the_kernel_the_model_declares(a, b, c):
    """A plane d = a·x + b·y + c: the training target is (−32a, −32b, 1)/‖·‖ for the authors' kernel
    (the default) and (−a, −b, 1)/‖·‖ for the normalised one, at every scale."""
    from ninet.config import NINetConfig
    from ninet.data.pyramid import targets_at_scale

    d = plane(a, b, c, h=64, w=96)
    normals, ok = normals_from_disparity(d)  # a sample's normals: true derivative
    valid = torch.ones_like(ok)
    for normalised, expected in ((False, unit([-32 * a, -32 * b, 1.0])), (True, unit([-a, -b, 1.0]))):
        gain = NINetConfig(normal_gt_normalised_kernel=normalised).normal_gain
        for s in (0, 2):
            t = targets_at_scale(d, valid, normals, ok, None, s, 1e6, normal_gain=gain)
            inner = t["normals"][0][:, t["normal_valid"][0, 0]]
            assert inner.shape[1] > 0 and (inner - torch.tensor(expected).view(3, 1)).abs().max() < 1e-5
    # the default kernel's target is the authors' kernel applied to the disparity itself
    t = targets_at_scale(d, valid, normals, ok, None, 0, 1e6, normal_gain=NINetConfig().normal_gain)
    direct, _ = normals_from_disparity(d, kernel="scharr", normalised=False)
    torch.testing.assert_close(t["normals"][..., 1:-1, 1:-1], direct[..., 1:-1, 1:-1])


def test_kernel_gains():
    from ninet.config import AUTHORS_KERNEL_GAIN

    assert kernel_gain("scharr", normalised=False) == AUTHORS_KERNEL_GAIN == 32.0
    assert kernel_gain("sobel", normalised=False) == 8.0 and kernel_gain("scharr") == 1.0
    k = gradient_kernels("scharr", normalised=False)
    assert (gradient_kernels("scharr") * AUTHORS_KERNEL_GAIN - k).abs().max() == 0
    with pytest.raises(ConfigError, match="prewitt"):
        kernel_gain("prewitt")
