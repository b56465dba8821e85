import json
import subprocess
import sys

import ninet
from ninet_cli.main import main


def test_info_shows_the_checkpoint(tmp_path, capsys):
    path = ninet.save_checkpoint(tmp_path / "m.safetensors", ninet.create_model("ldp", max_disp=96), metrics={"epe": 2.5})
    assert main(["info", str(path), "--json"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["variant"] == "ldp" and meta["config"]["max_disp"] == 96 and meta["metrics"]["epe"] == 2.5
    assert meta["tensors"] > 0
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ldp" in out and "config.propagation" in out and "local" in out


def test_info_on_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "weights.safetensors"
    bad.write_text("version https://git-lfs.github.com/spec/v1\n")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "weights.safetensors" in err and "LFS" in err


def test_console_script_exit_code_and_no_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "ninet_cli.main", "variants", "not-a-variant"], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr and "unknown variant 'not-a-variant'" in result.stderr
