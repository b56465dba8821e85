"""The ground-truth pyramid (§0, §5): targets at scale s against values computed by hand."""

import math

import torch

from ninet.data.normals import normal_pyramid, normals_from_disparity
from ninet.data.pyramid import targets_at_scale


def _map(values, dtype=torch.float64) -> torch.Tensor:
    """A (1, 1, h, w) map from nested lists."""
    t = torch.tensor(values, dtype=dtype)
    return t.view(1, 1, *t.shape)


def test_targets_at_scale_disparity_is_pooled_not_divided_and_range_checked():
    d = _map([[1.0, 3.0, 10.0, 10.0], [5.0, 7.0, 10.0, 300.0]])
    valid = torch.ones_like(d, dtype=torch.bool)
    t0 = targets_at_scale(d, valid, None, None, None, scale=0, max_disp=192.0)
    assert t0.keys() == {"disparity", "valid"}
    assert t0["valid"].flatten().tolist() == [True] * 7 + [False]  # 300 ≥ max_disp
    t1 = targets_at_scale(d, valid, None, None, None, scale=1, max_disp=192.0)
    assert t1["disparity"].flatten().tolist() == [4.0, 10.0]  # (1 + 3 + 5 + 7) / 4, full-resolution pixels
    assert t1["valid"].flatten().tolist() == [True, False]  # a block with an out-of-range pixel is invalid
    t1 = targets_at_scale(d, valid, None, None, None, scale=1, max_disp=400.0)
    assert t1["disparity"].flatten().tolist() == [4.0, 82.5] and t1["valid"].all()


def test_targets_at_scale_excludes_non_positive_and_invalid_ground_truth():
    d = _map([[0.0, -1.0, 5.0, float("nan")]])
    valid = _map([[True, True, True, False]], torch.bool)
    t = targets_at_scale(d, valid, None, None, None, scale=0, max_disp=192.0)
    assert t["valid"].flatten().tolist() == [False, False, True, False]


def test_targets_at_scale_normals_and_weights_by_hand():
    # two 2×2 blocks; the second has one normal-invalid pixel
    n = torch.zeros(1, 3, 2, 4, dtype=torch.float64)
    n[:, 2] = 1.0
    n[0, :, 0, 0] = torch.tensor([0.6, 0.0, 0.8], dtype=torch.float64)
    normal_valid = torch.ones(1, 1, 2, 4, dtype=torch.bool)
    normal_valid[0, 0, 1, 3] = False
    weight = _map([[1.5, 1.5, 1.0, 1.0], [1.0, 0.5, 1.0, 0.0]])
    d = torch.full((1, 1, 2, 4), 10.0, dtype=torch.float64)
    t = targets_at_scale(d, torch.ones_like(normal_valid), n, normal_valid, weight, scale=1, max_disp=192.0)
    mean = torch.tensor([0.6 / 4, 0.0, (0.8 + 3) / 4], dtype=torch.float64)  # (0.15, 0, 0.95)
    torch.testing.assert_close(t["normals"][0, :, 0, 0], mean / math.sqrt(0.15**2 + 0.95**2))
    torch.testing.assert_close(t["normals"][0, :, 0, 1], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    assert t["normal_valid"].flatten().tolist() == [True, False]
    assert t["normal_weight"].flatten().tolist() == [(1.5 + 1.5 + 1.0 + 0.5) / 4, 0.0]  # 1.125


def test_targets_at_scale_on_a_plane_equals_normals_of_the_downsampled_disparity():
    ys, xs = torch.meshgrid(
        torch.arange(32.0, dtype=torch.float64), torch.arange(32.0, dtype=torch.float64), indexing="ij"
    )
    d = (0.3 * xs - 0.2 * ys + 40.0).view(1, 1, 32, 32)
    n, n_valid = normals_from_disparity(d)
    for s, (expected, expected_valid) in enumerate(normal_pyramid(d)):
        t = targets_at_scale(d, torch.ones_like(n_valid), n, n_valid, None, scale=s, max_disp=192.0)
        both = t["normal_valid"] & expected_valid
        assert both.sum() > 0
        torch.testing.assert_close(t["normals"] * both, expected * both)
        assert torch.equal(t["normal_weight"], t["normal_valid"].double())


def test_targets_at_scale_drops_trailing_pixels():
    t = targets_at_scale(torch.ones(2, 1, 9, 10), torch.ones(2, 1, 9, 10, dtype=torch.bool), None, None, None, 2, 192.0)
    assert t["disparity"].shape == (2, 1, 2, 2)
