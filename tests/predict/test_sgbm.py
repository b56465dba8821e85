import numpy as np
import pytest

from ninet.errors import DataError
from ninet.predict import SGBMPredictor, fill_holes, open_predictor, sgbm_disparity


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


def test_a_pair_too_narrow_for_sgbm_is_refused():
    with pytest.raises(DataError, match="too narrow for SGBM"):
        SGBMPredictor().predict(np.zeros((20, 16, 3), np.uint8), np.zeros((20, 16, 3), np.uint8))
