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
from ninet.io.prediction import Prediction, write_prediction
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


HAND_CAMERA = ["--fx", 100, "--fy", 50, "--cx", 0.5, "--cy", 0.5, "--baseline", 0.1]
HAND_CAMERA += ["--no-edge-filter", "--no-outliers"]
#: the hand-computed cloud of test_hand_computed_2x2_with_explicit_intrinsics
HAND_POINTS = [[-0.005, -0.01, 1.0], [0.0025, -0.005, 0.5], [-0.01, 0.02, 2.0]]


def test_pred_folder_of_ninet_infer(tmp_path, capsys):
    disparity = np.array([[10.0, 20.0], [5.0, np.nan]], dtype=np.float32)
    confidence = np.array([[0.9, 0.2], [0.8, 0.9]], dtype=np.float32)
    normals = np.tile(np.float32([0.0, 0.0, 1.0]), (2, 2, 1))  # fronto-parallel in disparity space
    folder = tmp_path / "out"
    write_prediction(folder, Prediction(disparity, normals, confidence, seconds=0.1))
    out = tmp_path / "cloud.ply"
    assert run(["--pred", folder, *HAND_CAMERA, "--min-confidence", 0.5, "-o", out]) == 0
    printed = capsys.readouterr().out
    assert "wrote 2 points" in printed and "normals network" in printed and "confidence 1" in printed
    points, _, normals_back = _read(out)
    np.testing.assert_allclose(points, [HAND_POINTS[0], HAND_POINTS[2]], atol=1e-7)  # (1, 0) has confidence 0.2
    # n_cam = normalise(0, 0, −D) for n_d = (0, 0, 1): facing the camera
    np.testing.assert_allclose(normals_back, [[0, 0, -1], [0, 0, -1]], atol=1e-7)

    write_prediction(folder := tmp_path / "bare", Prediction(disparity, None, None, seconds=0.1))
    assert run(["--pred", folder, *HAND_CAMERA, "-o", out]) == 0
    assert "wrote 3 points" in capsys.readouterr().out
    np.testing.assert_allclose(_read(out)[0], HAND_POINTS, atol=1e-7)
    assert run(["--pred", folder, *HAND_CAMERA, "--min-confidence", 0.5, "-o", out]) == 2
    _one_line_error(capsys, "--min-confidence needs --confidence", "confidence.npy")


def test_pred_and_disp_are_alternatives(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    write_prediction(tmp_path / "out", Prediction(np.full((4, 6), 10.0, np.float32), None, None, seconds=0.0))
    for extra in (["--disp", disp], ["--normals", tmp_path / "n.npy"], ["--confidence", tmp_path / "c.npy"]):
        assert run(["--pred", tmp_path / "out", *extra, *camera, "-o", tmp_path / "c.ply"]) == 2
        _one_line_error(capsys, "--pred", "not both")
    assert run([*camera, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, "give --disp", "or --pred")
    assert run(["--pred", tmp_path / "nope", *camera, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, str(tmp_path / "nope"), "no such prediction folder")
    np.save(tmp_path / "out/normals.npy", np.zeros((4, 6), np.float32))
    assert run(["--pred", tmp_path / "out", *camera, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, str(tmp_path / "out/normals.npy"), "normals array (H, W, 3), got shape (4, 6)")
    assert not (tmp_path / "c.ply").exists()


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
    _one_line_error(capsys, f"{disp}: 6×4 but the image {image} is 6×5")
    assert out.read_text() == "an older cloud" and sorted(os.listdir(tmp_path)) == ["cloud.ply", "disp.npy", "left.png"]
    normals = tmp_path / "n.npy"
    np.save(normals, np.zeros((4, 6, 2)))
    assert run(["--disp", disp, *camera, "--normals", normals, "-o", out]) == 2
    _one_line_error(capsys, str(normals), "normals array (H, W, 3), got shape (4, 6, 2)")


def test_eth3d_size_must_match_the_calibration(fixtures, tmp_path, capsys):
    calib = min(glob.glob(str(fixtures / "eth3d_calib/two_view_training/*/calib.txt")))
    disp, _ = _inputs(tmp_path, (375, 1242))
    assert run(["--disp", disp, "--calib", calib, "-o", tmp_path / "c.ply"]) == 2
    _one_line_error(capsys, f"{disp}: 1242×375 but {calib} is for 942×489 images (W×H)")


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


# -- issue 14: every output and the camera are checked before any work; one line, nothing written --

#: P2 and P3 of KITTI object 000000: cx = 604.0814, cy = 180.5066 px, for 1242×375 images
KITTI_TEXT = (
    "P2: 707.0493 0 604.0814 45.75831 0 707.0493 180.5066 -0.3454157 0 0 1 0.004981016\n"
    "P3: 707.0493 0 604.0814 -334.1081 0 707.0493 180.5066 2.33066 0 0 1 0.003201153\n"
)


def _files(folder) -> dict:
    """Every file under ``folder`` → its bytes (a folder → None): what a refused command must leave as it was."""
    return {
        str(path.relative_to(folder)): None if path.is_dir() else path.read_bytes() for path in sorted(folder.rglob("*"))
    }


def _refused(capsys, tmp_path, argv, *words) -> str:
    """``ninet pointcloud ARGV`` exits 2 with one stderr line holding ``words``, and no file changes under tmp_path."""
    before = _files(tmp_path)
    assert ninet_cli.main.main(["pointcloud", *map(str, argv)]) == 2
    line = _one_line_error(capsys, *words)
    assert _files(tmp_path) == before
    return line


def test_bad_render_path_is_refused_before_any_work(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    old = tmp_path / "cloud.ply"
    old.write_bytes(b"an older cloud")
    argv = ["--disp", disp, *camera, "-o", old]
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "folder.png").mkdir()
    cases = [
        (tmp_path / "preview.jpg", "unsupported preview extension '.jpg'; supported: .png"),
        (tmp_path / "preview", "unsupported preview extension (none); supported: .png"),
        (tmp_path / "folder.png", "is a folder"),
        (tmp_path / "a_file" / "p.png", f"cannot write: {tmp_path / 'a_file'} is a file, not a folder"),
        (tmp_path / "a_file" / "deeper" / "p.png", f"{tmp_path / 'a_file'} is a file, not a folder"),
    ]
    for render, problem in cases:
        line = _refused(capsys, tmp_path, [*argv, "--render", render], problem)
        assert line.startswith(f"error: {render}: ")
    # checked before the disparity is even read: the missing input is not what is reported
    _refused(capsys, tmp_path, ["--disp", tmp_path / "nope.npy", *camera, "--render", tmp_path / "p.jpg"], "p.jpg")
    # a folder that does not exist yet is fine: it is created, as -o's is
    assert ninet_cli.main.main(["pointcloud", *map(str, argv), "--render", str(tmp_path / "new" / "p.png")]) == 0
    assert (tmp_path / "new" / "p.png").is_file() and old.read_bytes() != b"an older cloud"


def test_bad_cloud_path_is_refused_before_any_work(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "cloud.ply").mkdir()
    for out, problem in [
        (tmp_path / "cloud.ply", "is a folder, expected the name of a point-cloud file"),
        (tmp_path / "a_file" / "c.ply", "is a file, not a folder"),
        (tmp_path / "c.xyz", "unsupported point-cloud extension '.xyz'; supported: .ply, .pcd"),
    ]:
        line = _refused(capsys, tmp_path, ["--disp", disp, *camera, "-o", out, "--render", tmp_path / "p.png"], problem)
        assert line.startswith(f"error: {out}: ")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_unwritable_output_folder_is_refused(tmp_path, capsys):
    disp, camera = _inputs(tmp_path)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        for option in ("-o", "--render"):
            path = locked / ("c.ply" if option == "-o" else "p.png")
            _refused(capsys, tmp_path, ["--disp", disp, *camera, option, path], str(path), f"{locked} is not writable")
    finally:
        locked.chmod(0o755)


def test_calibration_and_values_are_not_mixed(tmp_path, capsys):
    calib, out = tmp_path / "calib.txt", tmp_path / "c.ply"
    calib.write_text(KITTI_TEXT)
    disp, _ = _inputs(tmp_path, (375, 1242))
    argv = ["--disp", disp, "--calib", calib, "-o", out]
    _refused(capsys, tmp_path, [*argv, "--fx", 700], f"error: {calib}: give the camera either", "(got --calib and --fx)")
    _refused(capsys, tmp_path, [*argv, "--cx", 3, "--baseline", 0.5], "not both (got --calib and --cx --baseline)")
    assert ninet_cli.main.main(["pointcloud", *map(str, argv)]) == 0 and out.is_file()


def test_principal_point_outside_the_image(tmp_path, capsys):
    calib, out = tmp_path / "calib.txt", tmp_path / "c.ply"
    calib.write_text(KITTI_TEXT)
    disp, _ = _inputs(tmp_path)  # 6×4: KITTI's (604.081, 180.507) is far outside
    outside = f"error: {calib}: principal point (604.081, 180.507) px lies outside the 6×4 (W×H) disparity {disp}"
    _refused(capsys, tmp_path, ["--disp", disp, "--calib", calib, "-o", out], outside)
    camera = ["--fx", 100, "--cx", 6, "--cy", 2, "--baseline", 0.1, "-o", out]
    _refused(capsys, tmp_path, ["--disp", disp, *camera], "--cx/--cy: principal point (6, 2) px lies outside the 6×4")
    # on the image up to the outer edges of the border pixels: x in [−0.5, 5.5], y in [−0.5, 3.5]
    edge = ["--fx", 100, "--cx", 5.5, "--cy", -0.5, "--baseline", 0.1, "-o", tmp_path / "c.ply"]
    assert ninet_cli.main.main(["pointcloud", "--disp", str(disp), *map(str, edge)]) == 0


def test_importing_the_command_loads_no_library(tmp_path):
    """`ninet --help` imports every command module: this one must not pull NumPy, OpenCV, Open3D or ninet's library."""
    import subprocess
    import sys

    code = (
        "import sys; import ninet_cli._util; before = set(sys.modules); import ninet_cli.pointcloud; "
        "print(' '.join(sorted(set(sys.modules) - before)))"
    )
    new = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    heavy = ("numpy", "cv2", "open3d", "torch", "ninet.io", "ninet.viz", "ninet.pointcloud", "ninet.geometry")
    assert [name for name in new if name.startswith(heavy)] == []
