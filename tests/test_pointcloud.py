import os

import numpy as np
import open3d as o3d
import pytest

from ninet.data.normals import normals_from_disparity_np
from ninet.errors import ConfigError, DataError
from ninet.geometry import Intrinsics, camera_normals_from_disparity_normals
from ninet.pointcloud import PointCloud, build_point_cloud, summary, write_point_cloud

#: fx·B = 10 px·m, principal point at the centre of a 2×2 image
HAND = Intrinsics.from_values(fx=100.0, fy=50.0, cx=0.5, cy=0.5, baseline=0.1)


def _finite(cloud: PointCloud) -> None:
    assert np.isfinite(cloud.points).all() and (cloud.points[:, 2] > 0).all()
    for extra in (cloud.colors, cloud.normals):
        assert extra is None or (np.isfinite(extra).all() and extra.shape == cloud.points.shape)
    assert cloud.pixels.shape == (len(cloud), 2) and cloud.pixels.dtype == np.int64


def _plane(shape=(60, 80), slope=(0.05, 0.02), base=20.0):
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    return base + slope[0] * xs + slope[1] * ys


def test_hand_computed_2x2():
    disparity = np.array([[10.0, 20.0], [5.0, np.nan]])
    image = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], dtype=np.uint8)
    cloud = build_point_cloud(disparity, HAND, image=image, edge_filter=False, estimate_normals=False)
    _finite(cloud)
    # Z = 10 / d; X = (x − 0.5)·Z/100; Y = (y − 0.5)·Z/50
    np.testing.assert_allclose(cloud.points, [[-0.005, -0.01, 1.0], [0.0025, -0.005, 0.5], [-0.01, 0.02, 2.0]])
    np.testing.assert_array_equal(cloud.pixels, [[0, 0], [1, 0], [0, 1]])
    np.testing.assert_array_equal(cloud.colors, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert cloud.normals is None and cloud.removed == {"invalid": 1, "outliers": 0}
    assert cloud.points.dtype == cloud.colors.dtype == np.float64


def test_filters_invalid_depth_and_confidence():
    disparity = np.array([[np.nan, -4.0, 0.3, np.inf], [10.0, 2.0, 20.0, 40.0]])
    confidence = np.array([[1.0, 1.0, 1.0, 1.0], [0.9, 0.9, 0.1, np.nan]])
    intr = Intrinsics.from_values(100, 100, 2, 1, 0.1)
    cloud = build_point_cloud(
        disparity, intr, confidence=confidence, min_confidence=0.5, max_depth=4.0, edge_filter=False
    )
    _finite(cloud)
    assert cloud.removed == {"invalid": 4, "max_depth": 1, "confidence": 2, "outliers": 0}  # d = 2 → 5 m
    np.testing.assert_array_equal(cloud.pixels, [[0, 1]])
    assert len(build_point_cloud(np.full((3, 3), np.nan), intr)) == 0


def test_min_disparity():
    cloud = build_point_cloud(np.array([[0.4, 0.6, 1.0]]), HAND, edge_filter=False, estimate_normals=False)
    assert len(cloud) == 2
    cloud = build_point_cloud(np.array([[0.4, 0.6, 1.0]]), HAND, min_disparity=0.8, estimate_normals=False)
    assert len(cloud) == 1


def test_edge_filter_drops_the_far_side_of_a_jump():
    disparity = np.full((20, 20), 10.0)  # background at 1 m
    disparity[:, 12:] = 40.0  # foreground at 0.25 m
    disparity[:, 11] = 20.0  # a flying pixel column between them
    intr = Intrinsics.from_values(100, 100, 10, 10, 0.1)
    cloud = build_point_cloud(disparity, intr, outliers=False, estimate_normals=False)
    _finite(cloud)
    assert cloud.removed["edges"] == 40  # column 10 (behind the flying pixels) and 11 (behind the foreground)
    kept_columns = set(cloud.pixels[:, 0].tolist())
    assert kept_columns == set(range(10)) | set(range(12, 20))
    # a smooth slanted plane loses nothing
    plane = build_point_cloud(_plane(), intr, outliers=False, estimate_normals=False)
    assert plane.removed["edges"] == 0 and len(plane) == 60 * 80


def test_statistical_outliers_are_removed():
    rng = np.random.default_rng(0)
    disparity = _plane()
    spikes = rng.choice(disparity.size, 25, replace=False)
    disparity.flat[spikes] = 200.0  # isolated points far in front of the plane
    intr = Intrinsics.from_values(200, 200, 40, 30, 0.1)
    cloud = build_point_cloud(disparity, intr, edge_filter=False, estimate_normals=False)
    _finite(cloud)
    survivors = set(map(tuple, cloud.pixels.tolist()))
    assert not any((int(i % 80), int(i // 80)) in survivors for i in spikes)
    assert cloud.removed["outliers"] >= 25 and len(cloud) > 0.9 * disparity.size


def test_network_normals_are_converted():
    intr = Intrinsics.from_values(200, 210, 40, 30, 0.1)
    disparity = _plane()
    nd, _ = normals_from_disparity_np(disparity.astype(np.float32))
    cloud = build_point_cloud(disparity, intr, normals=nd, edge_filter=False, outliers=False)
    _finite(cloud)
    expected = camera_normals_from_disparity_normals(nd, disparity, intr)[cloud.pixels[:, 1], cloud.pixels[:, 0]]
    np.testing.assert_allclose(cloud.normals, expected)
    nd[0, 0] = np.nan  # a pixel without a normal is dropped, not written as NaN
    cloud = build_point_cloud(disparity, intr, normals=nd, edge_filter=False, outliers=False)
    assert len(cloud) == disparity.size - 1 and np.isfinite(cloud.normals).all()


def test_estimated_normals_face_the_camera():
    intr = Intrinsics.from_values(200, 200, 40, 30, 0.1)
    disparity = _plane()
    cloud = build_point_cloud(disparity, intr, edge_filter=False, outliers=False)
    _finite(cloud)
    assert ((cloud.normals * cloud.points).sum(1) < 0).all()
    nd, _ = normals_from_disparity_np(disparity.astype(np.float32))
    true = camera_normals_from_disparity_normals(nd, disparity, intr)[30, 40]
    angles = np.degrees(np.arccos(np.clip(cloud.normals @ true, -1, 1)))
    assert np.median(angles) < 1.0


def test_size_mismatch_names_the_files():
    disparity = np.ones((540, 960))
    names = {"disparity": "disp.npy", "image": "left.png", "confidence": "conf.npy"}
    with pytest.raises(DataError, match="^disp.npy: 960×540 but the image left.png is 1242×375"):
        build_point_cloud(disparity, HAND, image=np.zeros((375, 1242, 3), np.uint8), sources=names)
    with pytest.raises(DataError, match="^disp.npy: 960×540 but the confidence conf.npy is 961×540"):
        build_point_cloud(disparity, HAND, confidence=np.ones((540, 961)), sources=names)
    with pytest.raises(DataError, match=r"^disparity: 960×540 but the normals is 10×10"):
        build_point_cloud(disparity, HAND, normals=np.ones((10, 10, 3)))
    with pytest.raises(DataError, match=r"^disp.npy: expected a \(H, W\) disparity map"):
        build_point_cloud(np.ones((4, 5, 3)), HAND, sources=names)
    with pytest.raises(DataError, match="real numbers"):
        build_point_cloud(np.array([["a"]]), HAND)
    with pytest.raises(ConfigError, match="min_confidence needs a confidence map"):
        build_point_cloud(disparity, HAND, min_confidence=0.5)
    eth3d = Intrinsics.from_values(540, 540, 470, 245, 0.06, size=(489, 942))  # a calib.txt's width, height
    with pytest.raises(DataError, match=r"^disp.npy: 960×540 but calib.txt is for 942×489 images \(W×H\)"):
        build_point_cloud(disparity, eth3d, sources={**names, "calib": "calib.txt"})
    assert len(build_point_cloud(np.full((489, 942), 20.0), eth3d, outliers=False, estimate_normals=False)) == 489 * 942


def test_principal_point_must_lie_on_the_image():
    names = {"disparity": "disp.npy", "calib": "calib.txt"}
    kitti = Intrinsics.from_values(707.0, 707.0, 604.08, 180.51, 0.54)  # for 1242×375 images
    outside = r"^calib.txt: principal point \(604.08, 180.51\) px lies outside the 311×94 \(W×H\) disparity disp.npy"
    with pytest.raises(DataError, match=outside):
        build_point_cloud(np.full((94, 311), 10.0), kitti, sources=names)  # quarter resolution
    cloud = build_point_cloud(np.full((375, 1242), 10.0), kitti, outliers=False, estimate_normals=False)
    assert len(cloud) == 375 * 1242
    # the image spans [−0.5, W − 0.5] × [−0.5, H − 0.5] (pixel centres at integers): its edges are inside
    for cx, cy in ((-0.5, -0.5), (1.5, 1.5)):
        build_point_cloud(np.full((2, 2), 10.0), Intrinsics.from_values(100, 100, cx, cy, 0.1), estimate_normals=False)
    for cx, cy in ((-0.51, 0.5), (0.5, 1.51)):
        with pytest.raises(DataError, match="lies outside the 2×2"):
            build_point_cloud(np.full((2, 2), 10.0), Intrinsics.from_values(100, 100, cx, cy, 0.1))


def test_summary():
    cloud = build_point_cloud(np.array([[10.0, 20.0], [5.0, 0.0]]), HAND, edge_filter=False, estimate_normals=False)
    assert summary(cloud) == {
        "points": 3,
        "depth_min": 0.5,
        "depth_median": 1.0,
        "depth_max": 2.0,
        "has_colors": False,
        "has_normals": False,
    }
    empty = build_point_cloud(np.zeros((2, 2)), HAND)
    assert summary(empty)["points"] == 0 and summary(empty)["depth_min"] is None


@pytest.mark.parametrize("suffix", [".ply", ".pcd"])
def test_write_round_trip(tmp_path, suffix):
    intr = Intrinsics.from_values(200, 200, 40, 30, 0.1)
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    cloud = build_point_cloud(_plane(), intr, image=image, outliers=False)
    path = write_point_cloud(tmp_path / "out" / f"cloud{suffix}", cloud)
    assert path == tmp_path / "out" / f"cloud{suffix}"
    back = o3d.io.read_point_cloud(str(path))
    points, colors, normals = (np.asarray(a) for a in (back.points, back.colors, back.normals))
    assert len(points) == len(cloud) == 60 * 80
    assert np.isfinite(points).all() and np.isfinite(normals).all()
    np.testing.assert_allclose(points, cloud.points, rtol=1e-6)
    np.testing.assert_allclose(colors, cloud.colors, atol=1 / 255)
    np.testing.assert_allclose(normals, cloud.normals, atol=1e-6)
    assert sorted(os.listdir(path.parent)) == [path.name]  # no temporary left behind
    mask = os.umask(0o022)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # as open() would make it, not mkstemp's 0600


def test_write_errors_keep_the_old_file(tmp_path):
    old = tmp_path / "cloud.ply"
    old.write_text("precious")
    empty = build_point_cloud(np.zeros((2, 2)), HAND)
    with pytest.raises(DataError, match="cloud.ply: the point cloud is empty"):
        write_point_cloud(old, empty)
    with pytest.raises(DataError, match=r"cloud.xyz: unsupported point-cloud extension '.xyz'; supported: .ply, .pcd"):
        write_point_cloud(tmp_path / "cloud.xyz", empty)
    assert old.read_text() == "precious" and sorted(os.listdir(tmp_path)) == ["cloud.ply"]


def test_normals_of_the_authors_kernel_convert_with_their_gain():
    intr = Intrinsics.from_values(200, 210, 40, 30, 0.1)
    disparity = _plane()
    n1, _ = normals_from_disparity_np(disparity.astype(np.float32))
    n32, _ = normals_from_disparity_np(disparity.astype(np.float32), normalised=False)
    kw = dict(edge_filter=False, outliers=False)
    expected = build_point_cloud(disparity, intr, normals=n1, **kw).normals
    got = build_point_cloud(disparity, intr, normals=n32, normal_gain=32.0, **kw).normals
    np.testing.assert_allclose(got, expected, atol=1e-6)
