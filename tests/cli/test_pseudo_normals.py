import pytest

from ninet_cli.main import main


@pytest.mark.parametrize("args, fragment", [
    (["--precision", "fp8"], "'fp8' is not one of"),
    (["--device", "tpu"], "'tpu' is not auto, cpu, cuda"),
    (["--device", "cuda"], "the sgbm teacher runs OpenCV on the CPU"),
])  # fmt: skip
def test_bad_options_are_one_line_and_write_nothing(fixtures, tmp_path, capsys, args, fragment):
    out = tmp_path / "cache"
    assert main(["pseudo-normals", f"kitti2015:{fixtures / 'kitti2015'}", "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err, err
    assert not out.exists()
