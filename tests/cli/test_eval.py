import csv
import json

import pytest
import torch

from ninet.errors import CheckpointError, NinetError
from ninet_cli.main import main
from tests.cli.test_infer import snapshot


def finite(x) -> bool:
    return x is not None and x == x and abs(x) != float("inf")


def run_cli(monkeypatch, args: list[str]) -> int:
    """``ninet eval ARGS`` through ninet_cli.main's error mapping."""
    return main(["eval", *args])


def test_cli_table_and_csv(monkeypatch, capsys, fixtures, tmp_path):
    out_csv = tmp_path / "rows.csv"
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'teddy'}"
    assert run_cli(monkeypatch, [spec, "--method", "sgbm", "--csv", str(out_csv)]) == 0
    out = capsys.readouterr().out
    for text in (
        "ninet eval middlebury:",
        ": OpenCV SGBM, holes filled",  # the title names the method that ran
        "EPE (avgerr) px",  # Middlebury's avgerr is the EPE: one row, both names
        "D1 %",
        "RMSE (rms) px",
        "1 image (all)",
        "noc",
        "occ",
        "border",
        "normal median",
        "raw SGBM density",
        "occlusion: dataset",
        "confidence > 0.5 on",  # SGBM's matched pixels against its filled holes
        "sparsification AUC",
        "normal spread (median angle to the mean normal, at the gain normals.png shows): predicted",
    ):
        assert text in out, text
    assert "fg" not in out.split("metric")[1].split("\n")[0]  # no KITTI regions for Middlebury
    assert "AvgErr" not in out and out.count("EPE") == 1
    with open(out_csv, newline="") as handle:
        assert len(list(csv.DictReader(handle))) == 1


def test_cli_json_prints_only_the_object(monkeypatch, capsys, fixtures):
    spec = f"middlebury:{fixtures / 'middlebury2001_2003'}"
    assert run_cli(monkeypatch, [spec, "--method", "sgbm", "--json", "--limit", "1", "--max-disp", "64"]) == 0
    out = capsys.readouterr().out
    obj = json.loads(out)
    assert finite(obj["epe"]) and obj["images"] == 1 and obj["max_disp"] == 64 and obj["rows"][0]["name"] == "barn1"


def test_cli_bad_input_is_one_line_and_exit_2(monkeypatch, capsys, fixtures, tmp_path):
    assert run_cli(monkeypatch, ["nosuch:/data", "--method", "sgbm"]) == 2
    assert "error:" in capsys.readouterr().err
    pickle_file = tmp_path / "model.pt"
    torch.save({"weights": torch.zeros(3)}, pickle_file)
    assert run_cli(monkeypatch, [f"sceneflow:{fixtures / 'flyingthings3d'}", "--checkpoint", str(pickle_file)]) == 2
    err = capsys.readouterr().err
    assert "safetensors" in err and "Traceback" not in err
    assert issubclass(CheckpointError, NinetError)


def test_the_title_names_the_network_and_its_checkpoint(monkeypatch, capsys, fixtures, tmp_path):
    import ninet

    checkpoint = ninet.save_checkpoint(tmp_path / "tiny.safetensors", ninet.create_model("baseline", width=0.125))
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    assert run_cli(monkeypatch, [spec, "--checkpoint", str(checkpoint)]) == 0
    title = capsys.readouterr().out.split("\n")[0]
    assert "network" in title and "tiny.safetensors" in title and "variant baseline" in title and "fp32 on cpu" in title


def test_set_evaluates_the_checkpoint_with_the_option_and_names_it(monkeypatch, capsys, fixtures, tmp_path):
    import ninet

    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)  # off the zero-initialised affinities, so NDP moves the disparity
    checkpoint = ninet.save_checkpoint(tmp_path / "tiny.safetensors", model)
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    reports = {}
    for iterations in (1, 3):
        args = [spec, "--checkpoint", str(checkpoint), "--json", "--set", f"propagation_iterations={iterations}"]
        assert run_cli(monkeypatch, args) == 0
        reports[iterations] = json.loads(capsys.readouterr().out)
    assert reports[3]["checkpoint"].endswith("with propagation_iterations=3")
    assert reports[1]["epe"] != reports[3]["epe"]  # NDP ran three times


@pytest.mark.parametrize("args, fragment", [
    (["--method", "sgbm", "--checkpoint", "model.safetensors"], "method sgbm runs OpenCV SGBM, not a checkpoint"),
    (["--method", "sgbm", "--precision", "fp8"], "'fp8' is not one of"),
    (["--method", "sgbm", "--device", "tpu"], "'tpu' is not auto, cpu, cuda"),
    (["--method", "magic"], "known methods: network, sgbm"),
    (["--method", "sgbm", "--set", "propagation_iterations=2"], "--set propagation_iterations: method sgbm has no network"),
])  # fmt: skip
def test_nonsense_options_are_refused_in_one_line(monkeypatch, capsys, fixtures, tmp_path, args, fragment):
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    csv_path = tmp_path / "rows.csv"
    assert run_cli(monkeypatch, [spec, *args, "--csv", str(csv_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err, err
    assert snapshot(tmp_path) == {}  # no CSV written


@pytest.mark.parametrize("args, fragment", [
    (["--breakdown-png", "{tmp}/errors.jpg"], "unsupported breakdown picture extension '.jpg'; supported: .png"),
    (["--csv", "{tmp}"], "is a folder, expected the name of a CSV file to write"),
    (["--csv", "{tmp}/rows.csv/x.csv", "--breakdown"], "cannot write:"),
])  # fmt: skip
def test_unwritable_outputs_are_refused_before_any_pair_is_evaluated(monkeypatch, capsys, fixtures, tmp_path, args, fragment):
    import ninet.eval
    import ninet.eval.breakdown

    def never(*_, **__):
        raise AssertionError("evaluated before the outputs were checked")

    monkeypatch.setattr(ninet.eval, "evaluate", never)
    monkeypatch.setattr(ninet.eval.breakdown, "evaluate_breakdown", never)
    (tmp_path / "rows.csv").write_text("kept\n")  # a file where a folder would have to be
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    code = run_cli(monkeypatch, [spec, "--method", "sgbm", *[a.format(tmp=tmp_path) for a in args]])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err, err
    assert (tmp_path / "rows.csv").read_text() == "kept\n" and sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]
