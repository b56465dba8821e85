import json

import pytest

import ninet
from ninet_cli.main import main

TINY = ["--width", "0.125", "--data", "synth:4@64x128", "--crop", "64x128", "--batch-size", "2", "--precision", "fp32", "--device", "cpu"]


def test_train_writes_a_run(tmp_path, capsys):
    assert main(["train", "--variant", "ndp", "--steps", "2", *TINY, "--out", str(tmp_path), "--name", "r"]) == 0
    out = capsys.readouterr().out
    assert "done: 2 steps" in out and (tmp_path / "r" / "last.safetensors").exists()
    rows = [json.loads(line) for line in (tmp_path / "r" / "metrics.jsonl").read_text().splitlines()]
    assert {"step", "loss"} <= set(rows[0]) and any(r.get("split") == "val" for r in rows)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["train", "--variant", "nope"], "known variants: baseline"),
        (["train", "--data", "synth:4@64x128", "--crop", "128x256", "--steps", "1"], "larger than its images"),
        (["train", "--data", "sceneflow:/no/such/folder", "--steps", "1"], "/no/such/folder: not a folder"),
        (["train", "--crop", "100x200"], "multiples of 64"),
        (["train", "--precision", "fp8"], "'--precision': 'fp8' is not one of auto, fp32, bf16, fp16"),
        (["train", "--device", "tpu"], "'--device': 'tpu' is not auto, cpu, cuda or cuda:N"),
        (["train", "--preset", "imagenet"], "unknown preset"),
        (["train", *TINY, "--steps", "1", "--lr-scale", "window_match=fast"], "--lr-scale window_match=fast: the factor must be a number"),
        (["train", *TINY, "--steps", "1", "--lr-scale", "window_match=20"], "--lr-scale window_match: no parameter of the model is named so"),
        (["train", *TINY, "--steps", "1", "--lr-scale", "residual=-1"], "--lr-scale residual=-1.0: needs a parameter-name prefix and a finite factor > 0"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(tmp_path, capsys, args, fragment):
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "not a ninet run folder" in capsys.readouterr().err


def test_finetune_on_kitti_fixtures(tmp_path, capsys, fixtures):
    start = ninet.save_checkpoint(tmp_path / "start.safetensors", ninet.create_model("arl-ndp", width=0.125))
    code = main(["finetune", "--from", str(start), "--kitti2012", str(fixtures / "kitti2012"), "--kitti2015", str(fixtures / "kitti2015"),
                 "--steps", "2", "--crop", "128x256", "--batch-size", "1", "--precision", "fp32", "--device", "cpu",
                 "--out", str(tmp_path), "--name", "ft"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    for stage in ("1-mixed", "2-kitti2012", "3-kitti2015"):
        assert (tmp_path / "ft" / stage / "last.safetensors").exists()
        config = json.loads((tmp_path / "ft" / stage / "config.json").read_text())["train"]
        assert config["lr"] == 1e-5 and config["milestones"] == []
    assert json.loads((tmp_path / "ft" / "2-kitti2012" / "config.json").read_text())["train"]["init_checkpoint"].endswith(
        "1-mixed/best.safetensors"
    )
    assert "mixed" in out and "kitti2015" in out and "D1-all" in out
