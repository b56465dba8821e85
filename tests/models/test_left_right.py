import numpy as np
import torch

from ninet.models.left_right import forward_warp, left_right_consistent


def test_the_forward_warp_equals_a_loop_with_the_nearest_surface_winning():
    rng = np.random.default_rng(2)
    d = rng.integers(0, 5, (2, 1, 4, 9)).astype(np.float64) + rng.uniform(-0.3, 0.3, (2, 1, 4, 9))
    valid = rng.random(d.shape) > 0.2
    got = forward_warp(torch.from_numpy(d), torch.from_numpy(valid)).numpy()
    for b in range(2):
        for y in range(4):
            row = np.full(9, -1.0)
            for x in range(9):
                t = x - int(np.round(d[b, 0, y, x]))
                if valid[b, 0, y, x] and 0 <= t < 9:
                    row[t] = max(row[t], d[b, 0, y, x])  # the largest disparity: the nearest surface
            for x in np.where(row < 0)[0]:  # never landed on: the row's background fill
                left = [row[i] for i in range(x - 1, -1, -1) if row[i] >= 0][:1]
                right = [row[i] for i in range(x + 1, 9) if row[i] >= 0][:1]
                row[x] = min(left + right)
            np.testing.assert_allclose(got[b, 0, y], row, rtol=0, atol=1e-12)


def test_consistency_equals_a_loop_over_the_pixels():
    rng = np.random.default_rng(5)
    d = rng.uniform(0, 6, (1, 1, 3, 10))
    d[0, 0, 1, 4] = np.nan
    right = rng.uniform(0, 6, (1, 1, 3, 10))
    got = left_right_consistent(torch.from_numpy(d), torch.from_numpy(right), 1.0).numpy()
    for y in range(3):
        for x in range(10):
            if not np.isfinite(d[0, 0, y, x]):
                assert not got[0, 0, y, x]
                continue
            t = min(max(x - int(np.round(d[0, 0, y, x])), 0), 9)
            assert got[0, 0, y, x] == (abs(d[0, 0, y, x] - right[0, 0, y, t]) <= 1.0)


def test_a_matched_pair_is_consistent_and_an_occlusion_is_not():
    """Two planes, the near one (8 px) in front of a far one (2 px): the far pixels just left of the near plane
    are hidden in the right view, and they alone fail the check."""
    w = 40
    left = torch.full((1, 1, 1, w), 2.0)
    left[..., 20:30] = 8.0
    right = forward_warp(left, torch.ones_like(left, dtype=torch.bool))
    ok = left_right_consistent(left, right, 0.5)[0, 0, 0]
    hidden = torch.zeros(w, dtype=torch.bool)
    hidden[14:20] = True  # x − 2 lands on right pixels 12…17, which the near plane (20…29 − 8 = 12…21) covers
    # x = 0, 1 fall off the right view's left edge: compared with its border pixel, which the far plane holds
    assert torch.equal(ok, ~hidden)
