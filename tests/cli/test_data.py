import json

import numpy as np
import pytest

from ninet_cli.main import main


def check(capsys, spec, *extra):
    code = main(["data", "check", spec, "--json", *extra])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.mark.parametrize(
    "folder, kind, pairs, with_disparity",
    [
        ("kitti2015", "kitti2015", 5, 3),
        ("kitti2012", "kitti2012", 2, 2),
        ("flyingthings3d", "sceneflow", 2, 2),
        ("middlebury2001_2003", "middlebury", 12, 12),
        ("sceneflow_flat", "folder", 1, 1),
    ],
)
def test_every_fixture_folder_is_recognised(capsys, fixtures, folder, kind, pairs, with_disparity):
    report = check(capsys, f"{kind}:{fixtures / folder}")
    assert (report["pairs"], report["with_disparity"]) == (pairs, with_disparity)


def test_kitti_report_names_frames_without_ground_truth(capsys, fixtures):
    report = check(capsys, f"kitti2015:{fixtures / 'kitti2015'}")
    part = report["datasets"][0]
    assert part["splits"] == {"training": 5} and part["sizes"] == {"1242x375": 5}
    assert sum("000002_10.png" in p for p in report["problems"]) == 1
    assert 0.1 < part["disparity"]["density"] < 0.7 and 0 < part["disparity"]["min"] < part["disparity"]["max"] < 256


def test_table_output(capsys, fixtures):
    assert main(["data", "check", f"sceneflow:{fixtures / 'flyingthings3d'}"]) == 0
    out = capsys.readouterr().out
    assert "sceneflow" in out and "960×540 (2)" in out and "2 pairs, 2 with disparity" in out


def test_synth_writes_what_sceneflow_reads_back(capsys, tmp_path):
    from ninet.data.sceneflow import sceneflow
    from ninet.data.synth.scene import SynthConfig, render_scene

    out = tmp_path / "synth"
    assert main(["synth", str(out), "--count", "3", "--size", "64x96", "--seed", "11"]) == 0
    capsys.readouterr()
    report = check(capsys, f"sceneflow:{out}")
    assert (report["pairs"], report["with_disparity"]) == (3, 3)
    data = sceneflow(out, "train")
    scene = render_scene(12, SynthConfig.for_size(64, 96))
    assert scene["occlusion"].mean() < 0.5 and scene["disparity"].max() <= 32
    sample = data[1]
    assert np.array_equal((sample.left.numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8), scene["left"])
    assert np.array_equal(sample.disparity[0].numpy(), scene["disparity"])
    np.testing.assert_array_equal(sample.normals.numpy().transpose(1, 2, 0), scene["normals"])
    assert sample.has_occlusion and np.array_equal(sample.occlusion[0].numpy(), scene["occlusion"])


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["data", "check", "imagenet:/x"], "unknown dataset spec"),
        (["data", "check", "kitti2015:/no/such/folder"], "/no/such/folder: not a folder"),
        (["synth", "/tmp/x", "--size", "big"], "size 'big'"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, args, fragment):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1


def test_empty_folder_is_exit_2(capsys, tmp_path):
    assert main(["data", "check", f"folder:{tmp_path}"]) == 2
    assert "no stereo pairs" in capsys.readouterr().err


def test_pseudo_normals_command(capsys, fixtures, tmp_path):
    assert main(["pseudo-normals", f"kitti2012:{fixtures / 'kitti2012'}", "-o", str(tmp_path)]) == 0
    assert len(list((tmp_path / "kitti2012").glob("*.npz"))) == 2
    assert f"@normals={tmp_path}" in capsys.readouterr().out


def _tree(folder):
    """Every file under ``folder`` with its bytes: what a refused command must leave alone."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line(capsys, fragment):
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err


def test_data_check_negative_samples_is_one_line(capsys):
    assert main(["data", "check", "synth", "--samples", "-3"]) == 2
    _one_line(capsys, "--samples")


def test_synth_refuses_a_folder_with_scenes_and_keeps_them(capsys, tmp_path):
    out = tmp_path / "s"
    assert main(["synth", str(out), "--count", "3", "--size", "32x48"]) == 0
    before = _tree(out)
    capsys.readouterr()
    assert main(["synth", str(out), "--count", "1", "--size", "32x48", "--seed", "5"]) == 2
    _one_line(capsys, "--overwrite")
    assert _tree(out) == before


def test_synth_overwrite_replaces_the_run_whole(capsys, tmp_path):
    out = tmp_path / "s"
    assert main(["synth", str(out), "--count", "3", "--size", "32x48"]) == 0
    assert main(["synth", str(out), "--count", "1", "--size", "32x48", "--seed", "5", "--overwrite"]) == 0
    assert json.loads((out / "synth.json").read_text())["count"] == 1
    lefts = sorted((out / "frames_cleanpass").rglob("left/*.png"))
    assert [p.name for p in lefts] == ["0000.png"]  # scenes 1 and 2 of the old run are gone


@pytest.mark.parametrize("size, fragment", [("100000x100000", "Mpx"), ("8000x8000", "Mpx")])
def test_synth_refuses_huge_sizes_before_rendering(capsys, tmp_path, size, fragment):
    out = tmp_path / "s"
    assert main(["synth", str(out), "--size", size]) == 2
    _one_line(capsys, fragment)
    assert not out.exists()


def test_synth_into_a_file_is_one_line(capsys, tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("keep")
    assert main(["synth", str(target), "--count", "1", "--size", "32x48"]) == 2
    _one_line(capsys, "not a folder")
    assert target.read_text() == "keep"
    assert main(["synth", str(target / "sub"), "--count", "1", "--size", "32x48"]) == 2
    _one_line(capsys, "is a file")
