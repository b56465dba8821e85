import numpy as np
import pytest
import torch

from ninet.data.normals import downsample_disparity, normal_pyramid, normals_from_disparity_np
from ninet.disparity_normals import normals_from_disparity
from tests.test_disparity_normals import PLANES, plane, unit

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


