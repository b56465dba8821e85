import glob
import os

import cv2
import numpy as np
import open3d as o3d
import pytest
import typer

import ninet_cli.main
from ninet.data.normals import normals_from_disparity_np
from ninet.errors import NinetError
from ninet.io.pfm import write_pfm
from ninet_cli._util import err_console
from ninet_cli.pointcloud import pointcloud_command

KITTI_OBJECT = "kitti_calib/object/training/calib/000000.txt"

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
app.command("pointcloud")(pointcloud_command)
app.command("unused")(lambda: None)  # two commands: the first argument stays the command name, as in ninet


def run(argv: list[str]) -> int:
    """``ninet pointcloud ARGV`` on a local app, with ninet_cli.main's mapping: NinetError → one line, exit 2."""
    try:
        app(args=["pointcloud", *map(str, argv)], prog_name="ninet", standalone_mode=False)
        return 0
    except NinetError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", markup=True, highlight=False)
        return 2


def _one_line_error(capsys, *words) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for word in words:
        assert word in err, err
    return err


def _read(path):
    cloud = o3d.io.read_point_cloud(str(path))
    return np.asarray(cloud.points), np.asarray(cloud.colors), np.asarray(cloud.normals)


def test_hand_computed_2x2_with_explicit_intrinsics(tmp_path, capsys):
    disp = tmp_path / "disp.npy"
    np.save(disp, np.array([[10.0, 20.0], [5.0, np.nan]], dtype=np.float32))
    out = tmp_path / "cloud.ply"
    argv = ["--disp", disp, "--fx", 100, "--fy", 50, "--cx", 0.5, "--cy", 0.5, "--baseline", 0.1, "-o", out]
    assert run([*argv, "--no-edge-filter", "--no-outliers"]) == 0
    printed = capsys.readouterr().out
    assert "wrote 3 points" in printed and "depth 0.500–2.000 m" in printed
    points, colors, normals = _read(out)
    # Z = fx·B / d = 10 / d; X = (x − 0.5)·Z/100; Y = (y − 0.5)·Z/50
    np.testing.assert_allclose(points, [[-0.005, -0.01, 1.0], [0.0025, -0.005, 0.5], [-0.01, 0.02, 2.0]], atol=1e-7)
    assert len(colors) == 0 and len(normals) == 3 and np.isfinite(normals).all()


def _kitti_scene(shape=(375, 1242)):
    """A road plane 1.65 m below a KITTI camera (P2 of object 000000) and a fronto-parallel box at 10 m; sky is NaN."""
    fx, cy, baseline = 707.0493, 180.5066, (45.75831 + 334.1081) / 707.0493
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    with np.errstate(invalid="ignore"):
        disparity = np.where(ys > cy + 2, fx * baseline * (ys - cy) / (fx * 1.65), np.nan)
    box = (ys > 120) & (ys < 230) & (xs > 500) & (xs < 700)
    disparity[box] = fx * baseline / 10.0
    return disparity.astype(np.float32), box


def test_kitti_calib_with_a_synthetic_disparity(fixtures, tmp_path, capsys):
    disparity, box = _kitti_scene()
    disp, image, out = tmp_path / "disp.pfm", tmp_path / "left.png", tmp_path / "kitti.ply"
    write_pfm(disp, disparity)
    rgb = np.zeros((375, 1242, 3), np.uint8)
    rgb[..., 0] = 200
    rgb[box] = (0, 0, 255)
    cv2.imwrite(str(image), rgb[:, :, ::-1])
    argv = ["--disp", disp, "--calib", fixtures / KITTI_OBJECT, "--image", image, "--max-depth", 40, "-o", out]
    assert run(argv) == 0
    printed = capsys.readouterr().out
    points, colors, normals = _read(out)
    assert f"wrote {len(points):,} points" in printed and len(points) > 100_000
    assert np.isfinite(points).all() and np.isfinite(colors).all() and np.isfinite(normals).all()
    assert points[:, 2].max() <= 40.0 and points[:, 2].min() > 0
    blue = colors[:, 2] > 0.5
    np.testing.assert_allclose(points[blue, 2], 10.0, rtol=1e-5)  # the box, at 10 m
    road = ~blue & (points[:, 2] < 30)
    np.testing.assert_allclose(points[road, 1], 1.65, rtol=1e-4)  # the road, 1.65 m below (Y down)
    up = np.median(normals[road], axis=0)
    assert up[1] < -0.99, up  # road normals face the camera above it: −Y
    assert ((normals * points).sum(1) <= 1e-9).mean() > 0.99


def test_eth3d_calib_with_network_normals_and_render(fixtures, tmp_path, capsys):
    calib = min(glob.glob(str(fixtures / "eth3d_calib/two_view_training/*/calib.txt")))
    disparity = np.full((489, 942), np.nan, dtype=np.float32)  # calib.txt: width=942, height=489
    ys, xs = np.mgrid[150:330, 350:600]
    disparity[150:330, 350:600] = 8.0 + 0.02 * xs + 0.01 * ys  # a slanted wall; NaN elsewhere is filtered
    disparity[160, 360] = -3.0  # negative: filtered, not fatal
    nd, _ = normals_from_disparity_np(np.nan_to_num(disparity))
    disp, normals, out, preview = tmp_path / "disp.npy", tmp_path / "n.npy", tmp_path / "eth3d.pcd", tmp_path / "p.png"
    np.save(disp, disparity)
    np.save(normals, nd)
    assert run(["--disp", disp, "--calib", calib, "--normals", normals, "-o", out, "--render", preview]) == 0
    printed = capsys.readouterr().out
    assert "normals network" in printed and f"preview {preview}" in printed
    points, _, normal_back = _read(out)
    assert 0.9 * 180 * 250 < len(points) < 180 * 250 and np.isfinite(points).all()
    assert np.isfinite(normal_back).all() and ((normal_back * points).sum(1) < 0).all()
    picture = cv2.imread(str(preview))
    assert picture.shape == (480, 640, 3)
    background = picture[0, 0].astype(int)
    assert (np.abs(picture.astype(int) - background).sum(-1) > 12).mean() > 0.2
    print("preview renderer:", printed.strip().splitlines()[-1])


def test_real_kitti2015_ground_truth(fixtures, tmp_path, capsys):
    folder = fixtures / "kitti2015/training"
    if not (folder / "disp_occ_0/000000_10.png").exists():
        pytest.skip("no KITTI 2015 fixture")
    out = tmp_path / "real.ply"
    argv = ["--disp", folder / "disp_occ_0/000000_10.png", "--image", folder / "image_2/000000_10.png"]
    assert run([*argv, "--calib", fixtures / KITTI_OBJECT, "-o", out, "--max-depth", 80]) == 0
    points, colors, normals = _read(out)
    assert len(points) > 50_000 and np.isfinite(points).all() and np.isfinite(normals).all()
    assert len(colors) == len(points) and 0 < points[:, 2].min() and points[:, 2].max() <= 80


def _inputs(tmp_path, shape=(4, 6)):
    disp = tmp_path / "disp.npy"
    np.save(disp, np.full(shape, 10.0, dtype=np.float32))
    return disp, ["--fx", 100, "--cx", 3, "--cy", 2, "--baseline", 0.1]


def test_size_mismatch_is_one_line_naming_both_files(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    image = tmp_path / "left.png"
    cv2.imwrite(str(image), np.zeros((5, 6, 3), np.uint8))
    out = tmp_path / "cloud.ply"
    out.write_text("an older cloud")
    assert run(["--disp", disp, *camera, "--image", image, "-o", out]) == 2
    _one_line_error(capsys, f"{disp}: 4×6 but the image {image} is 5×6")
    assert out.read_text() == "an older cloud" and sorted(os.listdir(tmp_path)) == ["cloud.ply", "disp.npy", "left.png"]
    normals = tmp_path / "n.npy"
    np.save(normals, np.zeros((4, 6, 2)))
    assert run(["--disp", disp, *camera, "--normals", normals, "-o", out]) == 2
    _one_line_error(capsys, str(normals), "expected a (H, W, 3) normals array, got shape (4, 6, 2)")


def test_eth3d_size_must_match_the_calibration(fixtures, tmp_path, capsys):
    calib = min(glob.glob(str(fixtures / "eth3d_calib/two_view_training/*/calib.txt")))
    disp, _ = _inputs(tmp_path, (375, 1242))
    assert run(["--disp", disp, "--calib", calib, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, f"{disp}: 375×1242 but {calib} is for 489×942 images")


def test_missing_and_unreadable_files(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    missing = tmp_path / "nope.npy"
    assert run(["--disp", missing, *camera]) == 2
    _one_line_error(capsys, str(missing), "no such file")
    broken = tmp_path / "conf.npy"
    broken.write_text("version https://git-lfs.github.com/spec/v1\n")
    assert run(["--disp", disp, *camera, "--confidence", broken, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, str(broken), "Git LFS pointer")
    assert run(["--disp", disp, "--calib", tmp_path / "calib.txt"]) == 2
    _one_line_error(capsys, str(tmp_path / "calib.txt"), "no such file")


def test_calib_without_p2_p3(tmp_path, capsys):
    calib = tmp_path / "calib.txt"
    calib.write_text("P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP2: 7 0 6 4 0 7 1 0 0 0 1 0\n")
    disp, _ = _inputs(tmp_path)
    assert run(["--disp", disp, "--calib", calib, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, f"{calib}: KITTI calibration lacks P3")


def test_no_camera_and_bad_options(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    assert run(["--disp", disp, "--fx", 100, "--cx", 3]) == 2
    _one_line_error(capsys, "give --calib", "missing --cy --baseline")
    assert run(["--disp", disp, *camera, "-o", tmp_path / "cloud.obj"]) == 2
    _one_line_error(capsys, "cloud.obj", "supported: .ply, .pcd")
    assert run(["--disp", disp, *camera, "--min-confidence", 0.5]) == 2
    _one_line_error(capsys, "--min-confidence needs --confidence")
    assert run(["--disp", disp, "--fx", -1, "--cx", 3, "--cy", 2, "--baseline", 0.1]) == 2
    _one_line_error(capsys, "fx must be > 0")
    np.save(disp, np.full((4, 6), np.nan, dtype=np.float32))
    assert run(["--disp", disp, *camera, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, f"{disp}: no points left after filtering (24 invalid)")
    assert not (tmp_path / "c.ply").exists()


def test_registered_in_ninet_main(tmp_path, capsys):
    if not any(command.name == "pointcloud" for command in ninet_cli.main.app.registered_commands):
        pytest.skip("pointcloud is not registered in ninet_cli.main yet")
    disp, camera = _inputs(tmp_path)
    out = tmp_path / "cloud.ply"
    assert ninet_cli.main.main(["pointcloud", "--disp", str(disp), *map(str, camera), "-o", str(out)]) == 0
    assert "wrote 24 points" in capsys.readouterr().out and out.exists()
    assert ninet_cli.main.main(["pointcloud", "--disp", str(tmp_path / "nope.npy"), *map(str, camera)]) == 2
    _one_line_error(capsys, "nope.npy", "no such file")
