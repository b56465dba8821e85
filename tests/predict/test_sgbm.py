import numpy as np
import pytest

from ninet.errors import DataError
from ninet.predict import SGBMPredictor, fill_holes, open_predictor, sgbm_disparity
from ninet.predict.sgbm import search_range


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


def test_predictor_is_sgbm_with_holes_filled_and_says_where_it_estimated():
    rng = np.random.default_rng(1)
    import cv2

    texture = cv2.GaussianBlur((rng.random((60, 150, 3)) * 255).astype(np.uint8), (3, 3), 0)
    left, right = texture[:, 8:108], texture[:, 20:120]
    prediction = open_predictor("sgbm", max_disp=32).predict(left, right)
    raw, valid = sgbm_disparity(left, right, max_disp=32)
    assert np.array_equal(prediction.disparity, fill_holes(raw, valid)) and prediction.normals is None
    assert np.array_equal(prediction.confidence, valid.astype(np.float32))
    # float images in [0, 1] (a dataset sample's) are rounded back to the same uint8
    again = SGBMPredictor(32).predict(left.astype(np.float32) / 255, right.astype(np.float32) / 255)
    assert np.array_equal(again.disparity, prediction.disparity)


def test_search_range_is_a_multiple_of_16_below_the_width():
    assert search_range(192, 1242) == 192 and search_range(100, 1242) == 112
    assert search_range(192, 96) == 80  # OpenCV needs numDisparities < the image width
    with pytest.raises(DataError, match="too narrow for SGBM"):
        SGBMPredictor().predict(np.zeros((20, 16, 3), np.uint8), np.zeros((20, 16, 3), np.uint8))
