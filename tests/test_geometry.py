import doctest
import math

import numpy as np
import pytest

import ninet.geometry
from ninet.data.normals import normals_from_disparity_np
from ninet.errors import ConfigError, ShapeError
from ninet.geometry import (
    Intrinsics,
    camera_normals_from_disparity_normals,
    depth_from_disparity,
    points_from_depth,
    points_from_disparity,
    resolve_intrinsics,
)

def test_doctests():
    assert doctest.testmod(ninet.geometry).failed == 0


class TestIntrinsics:
    def test_from_values(self):
        intr = Intrinsics.from_values(fx=700, fy=690, cx=600.5, cy=180, baseline=0.54)
        assert (intr.fx, intr.fy, intr.cx, intr.cy, intr.baseline, intr.doffs) == (
            700.0,
            690.0,
            600.5,
            180.0,
            0.54,
            0.0,
        )
        assert isinstance(intr.fx, float)
        with pytest.raises(AttributeError):
            intr.fx = 1.0  # frozen

    @pytest.mark.parametrize(
        "field, value, words",
        [
            ("fx", 0.0, "fx must be > 0"),
            ("baseline", -0.1, "baseline must be > 0 (metres)"),
            ("cx", math.nan, "cx must be finite"),
        ],
    )
    def test_rejects_bad_values(self, field, value, words):
        values = {"fx": 700, "fy": 700, "cx": 600, "cy": 180, "baseline": 0.54}
        values[field] = value
        with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")):
            Intrinsics.from_values(**values)

    def test_size(self):
        assert Intrinsics.from_values(1, 1, 0, 0, 1, size=(375, 1242)).size == (375, 1242)
        for size in ((375,), (0, 5), (2.5, 3)):
            with pytest.raises(ConfigError, match="size must be"):
                Intrinsics.from_values(1, 1, 0, 0, 1, size=size)


class TestResolve:
    def test_explicit_values(self):
        intr = resolve_intrinsics(None, fx=100, cx=3, cy=2, baseline=0.1)
        assert intr == Intrinsics(fx=100.0, fy=100.0, cx=3.0, cy=2.0, baseline=0.1)  # fy defaults to fx, doffs to 0
        assert resolve_intrinsics(None, fx=100, fy=90, cx=3, cy=2, baseline=0.1, doffs=4).fy == 90.0

    def test_a_calibration_and_values_are_not_mixed(self):
        calib = Intrinsics(fx=700, fy=690, cx=600, cy=180, baseline=0.54, doffs=2.0, size=(375, 1242))
        assert resolve_intrinsics(calib) == calib
        mixed = r"^calib.txt: give the camera either .* not both \(got --calib and --cx --baseline\)$"
        with pytest.raises(ConfigError, match=mixed):
            resolve_intrinsics(calib, cx=601.5, baseline=0.5, calib_name="calib.txt")
        with pytest.raises(ConfigError, match="got --calib and --doffs"):
            resolve_intrinsics(calib, doffs=0.0)  # 0 is a value too

    def test_missing_and_bad_values(self):
        with pytest.raises(ConfigError, match="missing --cy --baseline"):
            resolve_intrinsics(None, fx=100, cx=3)
        with pytest.raises(ConfigError, match="fx must be > 0"):
            resolve_intrinsics(None, fx=-1, cx=3, cy=2, baseline=0.1)


class TestDepth:
    def test_hand_computed(self):
        intr = Intrinsics.from_values(100, 100, 0, 0, baseline=0.1)  # fx·B = 10 px·m
        d = np.array([[10.0, 20.0, 4.0], [0.0, -3.0, np.nan], [np.inf, -np.inf, 1e-320]])
        depth = depth_from_disparity(d, intr)
        assert depth.dtype == np.float64 and depth.shape == (3, 3)
        np.testing.assert_array_equal(depth[0], [1.0, 0.5, 2.5])
        assert np.isnan(depth[1:]).all()  # d ≤ 0, NaN, ±inf, overflow: NaN, never inf
        assert not np.isinf(depth).any()

    def test_doffs(self):
        intr = Intrinsics.from_values(100, 100, 0, 0, baseline=0.1, doffs=10.0)
        depth = depth_from_disparity(np.array([[10.0, 0.0, -10.0, -12.0]]), intr)
        np.testing.assert_allclose(depth[0, :2], [0.5, 1.0])  # 10 / (10 + 10), 10 / (0 + 10)
        assert np.isnan(depth[0, 2:]).all()  # d + doffs ≤ 0

    def test_shape_error(self):
        with pytest.raises(ShapeError, match=r"disparity: expected shape \(H, W\)"):
            depth_from_disparity(np.zeros((1, 2, 3)), Intrinsics.from_values(1, 1, 0, 0, 1))


def test_points_from_depth_hand_computed():
    intr = Intrinsics.from_values(fx=2.0, fy=4.0, cx=0.5, cy=0.5, baseline=1.0)
    depth = np.array([[1.0, 2.0], [3.0, np.nan]])
    points = points_from_depth(depth, intr)
    assert points.shape == (2, 2, 3) and points.dtype == np.float64
    # X = (x − 0.5)·Z/2, Y = (y − 0.5)·Z/4
    np.testing.assert_allclose(points[0, 0], [-0.25, -0.125, 1.0])
    np.testing.assert_allclose(points[0, 1], [0.5, -0.25, 2.0])
    np.testing.assert_allclose(points[1, 0], [-0.75, 0.375, 3.0])
    assert np.isnan(points[1, 1]).all()


def test_points_from_disparity_is_depth_then_points():
    intr = Intrinsics.from_values(100, 100, 0.5, 0.5, 0.1)
    points = points_from_disparity(np.array([[10.0, 20.0]]), intr)  # Z = 1, 0.5; X = (x − 0.5)·Z/100
    np.testing.assert_allclose(points, [[[-0.005, -0.005, 1.0], [0.0025, -0.0025, 0.5]]])


def _plane_disparity(normal, point, intr, shape):
    """Exact disparity of the 3-D plane n·P = n·point seen by ``intr``, and its camera-facing unit normal."""
    n = np.asarray(normal, dtype=np.float64)
    n /= np.linalg.norm(n)
    k = float(n @ np.asarray(point))
    if k > 0:  # face the camera: n·P < 0 on the plane
        n, k = -n, -k
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    rays = np.stack(((xs - intr.cx) / intr.fx, (ys - intr.cy) / intr.fy, np.ones_like(xs)), axis=-1)
    z = k / (rays @ n)
    assert (z > 0).all(), "the plane must be in front of the camera at every pixel"
    return intr.fx * intr.baseline / z - intr.doffs, n, k


def _angles_deg(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


@pytest.mark.parametrize(
    "normal, doffs",
    [((0.3, -0.4, -0.866), 0.0), ((-0.5, 0.2, -0.6), 7.5), ((0.0, -0.9, -0.45), 0.0), ((0.7, 0.1, -0.5), 3.0)],
)
def test_camera_normals_of_a_slanted_plane(normal, doffs):
    intr = Intrinsics.from_values(fx=400.0, fy=380.0, cx=81.0, cy=58.5, baseline=0.2, doffs=doffs)
    d, n_true, k = _plane_disparity(normal, (0.1, -0.05, 5.0), intr, (120, 160))
    assert np.abs(d).max() < 1e4
    nd, ok = normals_from_disparity_np(d.astype(np.float32))
    n_cam = camera_normals_from_disparity_normals(nd, d, intr)
    assert n_cam.shape == (120, 160, 3) and np.isfinite(n_cam).all()
    np.testing.assert_allclose(np.linalg.norm(n_cam, axis=-1), 1.0, atol=1e-12)
    angles = _angles_deg(n_cam[ok], n_true)
    assert angles.max() < 0.5, f"max angle {angles.max():.3f}°"
    # the points of the rendered disparity lie on the plane, and the normals face the camera
    points = points_from_disparity(d, intr)
    np.testing.assert_allclose(points @ n_true, k, rtol=1e-9, atol=1e-9)
    assert ((n_cam * points).sum(-1) < 0).all()


def test_exact_plane_normals_convert_exactly():
    """With the exact (−a, −b, 1) of the disparity plane the conversion is exact everywhere, border included."""
    intr = Intrinsics.from_values(fx=500.0, fy=520.0, cx=30.0, cy=20.0, baseline=0.3, doffs=2.0)
    d, n_true, _ = _plane_disparity((0.4, 0.3, -1.0), (0.0, 0.0, 4.0), intr, (40, 60))
    a, b = d[0, 1] - d[0, 0], d[1, 0] - d[0, 0]
    nd = np.broadcast_to(np.array([-a, -b, 1.0]) / np.linalg.norm([-a, -b, 1.0]), (40, 60, 3))
    n_cam = camera_normals_from_disparity_normals(nd, d, intr)
    assert _angles_deg(n_cam, n_true).max() < 1e-4


def test_fronto_parallel_plane_gives_minus_z():
    intr = Intrinsics.from_values(fx=300.0, fy=300.0, cx=10.0, cy=7.0, baseline=0.1)
    d = np.full((16, 24), 12.0)
    nd, _ = normals_from_disparity_np(d.astype(np.float32))
    n_cam = camera_normals_from_disparity_normals(nd, d, intr)
    np.testing.assert_allclose(n_cam, np.broadcast_to([0.0, 0.0, -1.0], n_cam.shape), atol=1e-12)


def test_normals_invalid_where_disparity_or_normal_is():
    intr = Intrinsics.from_values(fx=100.0, fy=100.0, cx=1.0, cy=1.0, baseline=0.1, doffs=1.0)
    d = np.array([[5.0, np.nan, -1.0, 5.0, 5.0]])
    nd = np.array([[[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, -1], [np.nan, 0, 1]]], dtype=np.float64)
    n_cam = camera_normals_from_disparity_normals(nd, d, intr)
    np.testing.assert_array_equal(n_cam[0, 0], [0.0, 0.0, -1.0])
    assert np.isnan(n_cam[0, 1:]).all()  # NaN d, d + doffs ≤ 0, n3 ≤ 0, NaN normal


def test_normals_shape_errors():
    intr = Intrinsics.from_values(1, 1, 0, 0, 1)
    with pytest.raises(ShapeError, match=r"normals_d: expected shape \(H, W, 3\)"):
        camera_normals_from_disparity_normals(np.zeros((4, 5, 2)), np.ones((4, 5)), intr)
    with pytest.raises(ShapeError, match="to match disparity"):
        camera_normals_from_disparity_normals(np.zeros((4, 5, 3)), np.ones((4, 6)), intr)


# ------------------------------------------------------------------ normals of another kernel gain (issue 16)


def test_rescale_normals_by_hand():
    # gain 32 → 1: (−0.6, 0, 0.8) is ∂d/∂x = 0.6/0.8/32 = 0.0234375 → (−0.0234375, 0, 1)/‖·‖
    got = ninet.geometry.rescale_normals(np.array([-0.6, 0.0, 0.8]), 32.0, 1.0)
    np.testing.assert_allclose(got, np.array([-0.0234375, 0.0, 1.0]) / math.hypot(0.0234375, 1.0), rtol=1e-12)
    back = ninet.geometry.rescale_normals(got, 1.0, 32.0)
    np.testing.assert_allclose(back, [-0.6, 0.0, 0.8], rtol=1e-12, atol=1e-15)
    import torch

    t = torch.tensor([[-0.6, 0.0, 0.8]], dtype=torch.float64).T.reshape(1, 3, 1, 1)
    np.testing.assert_allclose(ninet.geometry.rescale_normals(t, 32.0, 1.0, axis=1).flatten().numpy(), got, rtol=1e-12)
    same = np.zeros((2, 3))
    assert ninet.geometry.rescale_normals(same, 4.0, 4.0) is same
    np.testing.assert_array_equal(ninet.geometry.rescale_normals(same, 1.0, 32.0), same)  # a zero vector stays zero
    with pytest.raises(ConfigError, match="gain_to"):
        ninet.geometry.rescale_normals(same, 1.0, 0.0)
    with pytest.raises(ShapeError):
        ninet.geometry.rescale_normals(np.zeros((2, 4)), 1.0, 32.0)


def test_camera_normal_of_a_plane_is_the_same_from_either_kernel():
    """d = a·x + b·y + c: by hand, D − a(x − cx) − b(y − cy) = c + doffs + a·cx + b·cy at every pixel, so the
    camera normal is −normalise(fx·a, fy·b, c + doffs + a·cx + b·cy) = −normalise(100, −47.5, 32.5)."""
    a, b, c = 0.25, -0.125, 20.0
    intr = Intrinsics.from_values(fx=400.0, fy=380.0, cx=80.0, cy=60.0, baseline=0.2)
    ys, xs = np.mgrid[0:120, 0:160].astype(np.float64)
    d = a * xs + b * ys + c
    hand = -np.array([100.0, -47.5, 32.5]) / np.linalg.norm([100.0, -47.5, 32.5])
    for normalised, gain in ((True, 1.0), (False, 32.0)):
        nd, ok = normals_from_disparity_np(d.astype(np.float32), normalised=normalised)  # the target of that kernel
        n_cam = camera_normals_from_disparity_normals(nd, d, intr, gain=gain)
        np.testing.assert_allclose(n_cam[ok], np.broadcast_to(hand, n_cam[ok].shape), atol=2e-6)
    # the wrong gain is visibly wrong
    nd, ok = normals_from_disparity_np(d.astype(np.float32), normalised=False)
    assert _angles_deg(camera_normals_from_disparity_normals(nd, d, intr)[ok], hand).min() > 2
    with pytest.raises(ConfigError, match="gain"):
        camera_normals_from_disparity_normals(nd, d, intr, gain=-1.0)
