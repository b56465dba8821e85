"""OpenCV SGBM and its left-right-checked disparity (ninet.models.sgbm): a known shift, the search range, the
check against a pixel loop over SGBM's two maps, and the batched prior."""

import cv2
import numpy as np
import pytest
import torch

from ninet.errors import DataError
from ninet.models.sgbm import LR_MAX_DIFF_PX, checked_sgbm, search_range, sgbm_disparity, sgbm_prior


def _occluded_pair(h: int = 64, w: int = 160, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A far textured plane at 6 px and a near block at 16 px on columns 80…109, which hides the far pixels
    left of it (columns 70…79) from the right view."""
    rng = np.random.default_rng(seed)
    far = cv2.GaussianBlur((rng.random((h, w + 32, 3)) * 255).astype(np.uint8), (3, 3), 0)
    near = cv2.GaussianBlur((rng.random((h, w + 32, 3)) * 255).astype(np.uint8), (3, 3), 0)
    left, right = far[:, :w].copy(), far[:, 6 : w + 6].copy()  # right(x) = far(x + 6): left(x) = right(x − 6)
    left[:, 80:110], right[:, 64:94] = near[:, 80:110], near[:, 80:110]  # left(x) = right(x − 16) on the block
    return left, right


def test_sgbm_recovers_a_constant_shift():
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur((rng.random((120, 260, 3)) * 255).astype(np.uint8), (3, 3), 0)
    right = texture[:, 20:220]
    left = texture[:, 8:208]  # left(x) = texture(x + 8) = right(x − 12)
    disparity, valid = sgbm_disparity(left, right, max_disp=32)
    interior = valid[:, 40:-10]
    assert interior.mean() > 0.8
    assert np.median(np.abs(disparity[:, 40:-10][interior] - 12)) < 0.5


def test_search_range_is_a_multiple_of_16_below_the_width():
    assert search_range(192, 1242) == 192 and search_range(100, 1242) == 112
    assert search_range(192, 96) == 80  # OpenCV needs numDisparities < the image width
    with pytest.raises(DataError, match="16 px wide, too narrow for SGBM"):
        search_range(192, 16)


@pytest.mark.parametrize("max_diff", [0.5, LR_MAX_DIFF_PX, 3.0])
def test_the_checked_disparity_is_sgbm_where_a_pixel_loop_finds_the_right_view_agreeing(max_diff):
    left, right = _occluded_pair()
    d_l, v_l = sgbm_disparity(left, right, 32)
    mirrored, v_m = sgbm_disparity(right[:, ::-1].copy(), left[:, ::-1].copy(), 32)
    d_r, v_r = mirrored[:, ::-1], v_m[:, ::-1]
    h, w = d_l.shape
    expected = np.full((h, w), np.nan, np.float32)
    for y in range(h):
        for x in range(w):
            xr = x - round(float(d_l[y, x]))  # Python's round, half to even, like torch.round
            if v_l[y, x] and 0 <= xr < w and v_r[y, xr] and abs(d_l[y, x] - d_r[y, xr]) <= max_diff:
                expected[y, x] = d_l[y, x]
    got = checked_sgbm(left, right, 32, max_diff)
    np.testing.assert_array_equal(got, expected)
    kept = np.isfinite(got)
    assert 0.5 < kept[:, 32:].mean() < 0.95  # SGBM leaves the first 32 columns (its search range) empty
    assert kept[:, 71:79].mean() < 0.1  # the far pixels the block hides from the right view
    assert np.median(np.abs(got[:, 84:106][kept[:, 84:106]] - 16)) < 0.5
    assert np.median(np.abs(got[:, 40:68][kept[:, 40:68]] - 6)) < 0.5


def test_the_prior_is_the_checked_disparity_of_each_pair_of_a_batch():
    pairs = [_occluded_pair(seed=s) for s in (0, 1)]
    as_tensor = lambda views: torch.stack([torch.from_numpy(v).permute(2, 0, 1).float() / 255 for v in views])  # noqa: E731
    prior = sgbm_prior(as_tensor([p[0] for p in pairs]), as_tensor([p[1] for p in pairs]), 32)
    assert prior.shape == (2, 1, 64, 160) and prior.dtype == torch.float32
    for i, (left, right) in enumerate(pairs):
        np.testing.assert_array_equal(prior[i, 0].numpy(), checked_sgbm(left, right, 32))
    narrow = sgbm_prior(torch.rand(1, 3, 8, 16), torch.rand(1, 3, 8, 16), 32)
    assert narrow.shape == (1, 1, 8, 16) and torch.isnan(narrow).all()  # too narrow for SGBM: no prior
