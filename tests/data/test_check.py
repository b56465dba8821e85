"""``ninet data check``'s report (:func:`ninet.data.check.check_dataset`) on the real folders added for accuracy work."""

import pytest

from ninet.data.check import check_dataset


@pytest.mark.parametrize(
    "spec, pairs, with_disparity, ground_truth, sizes",
    [
        ("middlebury:{}/middlebury2005_2006", 26, 26, "every pair", None),
        ("drivingstereo:{}/drivingstereo", 10, 10, "every pair", {"881x400": 10}),
        ("middlebury:{}/middlebury2014/MiddEval3/trainingQ", 7, 7, "every pair", None),
        ("middlebury:{}/middlebury2014/MiddEval3/testQ", 15, 0, "no ground truth", None),
        ("eth3d:{}/eth3d", 19, 0, "no ground truth", None),
        ("karlsruhe:{}/karlsruhe", 56, 0, "no ground truth", {"1344x372": 56}),
        ("kitti_raw:{}/kitti_raw", 10, 0, "no ground truth", {"1242x375": 10}),
    ],
)
def test_new_folders_are_recognised(fixtures, spec, pairs, with_disparity, ground_truth, sizes):
    report = check_dataset(spec.format(fixtures))
    part = report["datasets"][0]
    assert (report["pairs"], report["with_disparity"], part["ground_truth"]) == (pairs, with_disparity, ground_truth)
    assert not report["problems"] and sum(part["sizes"].values()) == pairs
    if sizes is not None:
        assert part["sizes"] == sizes
    if with_disparity:
        assert 0 < part["disparity"]["min"] < part["disparity"]["max"] < 400 and 0 < part["disparity"]["density"] <= 1
    else:
        assert part["disparity"] == {"sampled": 0, "min": None, "max": None, "density": None}


def test_drivingstereo_density_is_the_lidar_share(fixtures):
    part = check_dataset(f"drivingstereo:{fixtures / 'drivingstereo'}")["datasets"][0]
    assert 0.15 < part["disparity"]["density"] < 0.28  # the README: LiDAR-derived, 15–28 % of pixels
    assert part["disparity"]["max"] < 881 / 4


def test_partial_ground_truth_says_so(fixtures):
    assert check_dataset(f"kitti2015:{fixtures / 'kitti2015'}")["datasets"][0]["ground_truth"] == "some pairs"
