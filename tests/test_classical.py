import numpy as np

from ninet.classical import fill_holes, sgbm_disparity


def test_fill_holes_equals_row_loop():
    rng = np.random.default_rng(0)
    disparity = rng.uniform(1, 50, (6, 9)).astype(np.float32)
    valid = rng.random((6, 9)) > 0.5
    valid[3] = False
    got = fill_holes(disparity, valid)
    median = np.median(disparity[valid])
    for y in range(6):
        for x in range(9):
            if valid[y, x]:
                assert got[y, x] == disparity[y, x]
                continue
            left = [disparity[y, i] for i in range(x - 1, -1, -1) if valid[y, i]][:1]
            right = [disparity[y, i] for i in range(x + 1, 9) if valid[y, i]][:1]
            assert got[y, x] == (min(left + right) if left + right else median)


def test_sgbm_recovers_a_constant_shift():
    rng = np.random.default_rng(0)
    texture = (rng.random((120, 260, 3)) * 255).astype(np.uint8)
    import cv2

    texture = cv2.GaussianBlur(texture, (3, 3), 0)
    right = texture[:, 20:220]
    left = texture[:, 8:208]  # left(x) = texture(x + 8) = right(x − 12)
    disparity, valid = sgbm_disparity(left, right, max_disp=32)
    interior = valid[:, 40:-10]
    assert interior.mean() > 0.8
    assert np.median(np.abs(disparity[:, 40:-10][interior] - 12)) < 0.5
