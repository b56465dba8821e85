import numpy as np
import pytest

from ninet.errors import ConfigError, DataError
from ninet.geometry import Intrinsics
from ninet.pointcloud import build_point_cloud
from ninet.viz.render import BACKGROUND, render_image, render_point_cloud
from tests.test_pointcloud import HAND, _plane


def _coverage(rgb: np.ndarray) -> float:
    return float((np.abs(rgb.astype(int) - np.array(BACKGROUND)).sum(-1) > 12).mean())


@pytest.fixture(scope="module")
def plane_cloud():
    intr = Intrinsics.from_values(200, 200, 40, 30, 0.1)
    return build_point_cloud(_plane(), intr, outliers=False)


def test_render_splat_shows_the_plane(tmp_path, plane_cloud):
    rgb, used = render_image(plane_cloud, (120, 160), renderer="splat")
    assert used == "splat" and rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert _coverage(rgb) > 0.3
    assert (rgb[0, 0] == BACKGROUND).all()


def test_render_point_cloud_writes_a_png(tmp_path, plane_cloud, caplog):
    caplog.set_level("INFO", logger="ninet.viz.render")
    path = render_point_cloud(plane_cloud, tmp_path / "preview.png", size=(240, 320))
    import cv2

    rgb = cv2.imread(str(path))[:, :, ::-1]
    assert rgb.shape == (240, 320, 3) and _coverage(rgb) > 0.3
    used = "open3d" if "open3d renderer" in caplog.text else "splat"
    assert f"with the {used} renderer" in caplog.text
    print(f"render_point_cloud used the {used} renderer")
    with pytest.raises(DataError, match="preview.jpg: unsupported preview extension '.jpg'; supported: .png"):
        render_point_cloud(plane_cloud, tmp_path / "preview.jpg")
    with pytest.raises(ConfigError, match="unknown renderer 'vtk'"):
        render_image(plane_cloud, renderer="vtk")


def test_render_empty_cloud_is_background():
    rgb, _ = render_image(build_point_cloud(np.zeros((2, 2)), HAND), (16, 16), renderer="splat")
    assert _coverage(rgb) == 0.0


def test_render_falls_back_when_open3d_cannot_start(monkeypatch, plane_cloud, caplog):
    import ninet.viz.render
    from ninet.errors import NinetError

    monkeypatch.setattr(ninet.viz.render, "_OPEN3D_CHILD", "import sys; sys.exit('EGL: no display')")
    rgb, used = render_image(plane_cloud, (60, 80))
    assert used == "splat" and _coverage(rgb) > 0.3
    assert "EGL: no display" in caplog.text and "splat renderer instead" in caplog.text
    with pytest.raises(NinetError, match="Open3D offscreen renderer failed: EGL: no display"):
        render_image(plane_cloud, (60, 80), renderer="open3d")
