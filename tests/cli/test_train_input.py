"""``ninet train`` / ``finetune`` / ``ablate`` refuse bad input with one line and exit 2, before anything is written.

Every refusal is checked three ways: the exit code, stderr (exactly one line naming the option or
file and the problem, no traceback), and the folder the command was pointed at (nothing created,
nothing changed).
"""

import hashlib
import json
import os

import pytest

import ninet
from ninet_cli.main import main

TINY = ["--width", "0.125", "--data", "synth:4@64x128", "--crop", "64x128", "--batch-size", "2", "--precision", "fp32",
        "--device", "cpu", "--val-every", "0"]  # fmt: skip


def snapshot(root):
    """Every file and folder under ``root`` with its bytes' sha256 (folders: None)."""
    if not root.exists():
        return {}
    return {
        str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


def refused(capsys, args, *fragments):
    """Run ``ninet ARGS``; assert exit 2 and one stderr line holding every fragment; return that line."""
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@pytest.mark.parametrize(
    "option, value, words",
    [
        ("--lr", "nan", "finite number > 0, got nan"),
        ("--lr", "inf", "finite number > 0"),
        ("--lr", "0", "> 0"),
        ("--steps", "0", "≥ 1, got 0"),
        ("--epochs", "nan", "finite number > 0"),
        ("--epochs", "-1", "> 0"),
        ("--batch-size", "0", "≥ 1"),
        ("--crop", "abc", "not HxW"),
        ("--crop", "8x8", "too small"),
        ("--crop", "96x128", "multiples of 64"),
        ("--milestones", "0.5,0.4,0.9", "increasing fractions"),
        ("--milestones", "0.5,0.75,1.5", "in (0, 1)"),
        ("--checkpoint-every", "0", "≥ 1"),
        ("--val-every", "-1", "≥ 0"),
        ("--workers", "-1", "≥ 0"),
        ("--seed", "-1", "≥ 0"),
        ("--log-every", "0", "greater than or equal to 1"),
    ],
)
def test_a_bad_number_is_one_line_before_anything_is_created(tmp_path, capsys, option, value, words):
    out = tmp_path / "runs"
    refused(capsys, ["train", *TINY, "--steps", "1", option, value, "--out", str(out)], option, words)
    assert not out.exists()


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    file = tmp_path / "runs.txt"
    file.write_text("not a folder")
    before = snapshot(tmp_path)
    refused(capsys, ["train", *TINY, "--steps", "1", "--out", str(file)], f"--out {file}", "is a file, not a folder")
    refused(capsys, ["train", *TINY, "--steps", "1", "--out", str(file / "sub")], str(file), "is a file, not a folder")
    assert snapshot(tmp_path) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_an_unwritable_out_is_refused(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        refused(capsys, ["train", *TINY, "--steps", "1", "--out", str(locked / "runs")], str(locked), "not writable")
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)


def test_a_folder_the_process_may_not_write_is_refused(tmp_path, capsys, monkeypatch):
    """The same refusal where the test cannot drop write permission (as root): the access check says no."""
    locked = tmp_path / "locked"
    locked.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: os.fspath(path) != str(locked) and real(path, mode, **kw))
    refused(capsys, ["train", *TINY, "--steps", "1", "--out", str(locked / "runs")], str(locked), "not writable")
    assert list(locked.iterdir()) == []


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--data", "sceneflow:/no/such/folder"], ["/no/such/folder", "not a folder"]),
        (["--data", "synth:4@64x128", "--crop", "128x256"], ["--crop 128x256", "larger than its images"]),
    ],
)
def test_a_failed_start_leaves_no_run_folder(tmp_path, capsys, args, fragments):
    out = tmp_path / "runs"
    refused(capsys, ["train", *TINY, "--steps", "1", *args, "--out", str(out), "--name", "r"], *fragments)
    assert not out.exists()


def test_initial_weights_that_do_not_fit_leave_no_run_folder(tmp_path, capsys):
    weights = ninet.save_checkpoint(tmp_path / "baseline.safetensors", ninet.create_model("baseline", width=0.125))
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    out = tmp_path / "runs"
    refused(capsys, ["train", *TINY, "--steps", "1", "--variant", "arl-ndp", "--init", str(weights), "--out", str(out)],
            str(weights))  # fmt: skip
    refused(capsys, ["train", *TINY, "--steps", "1", "--init", str(bad), "--out", str(out)], str(bad))
    assert not out.exists()


def test_a_run_that_fails_before_its_first_checkpoint_removes_its_folder(tmp_path, capsys, monkeypatch):
    from ninet.errors import DataError
    from ninet.train.trainer import Trainer

    def corrupt(self, batch):
        raise DataError("left_0001.png: truncated PNG")

    monkeypatch.setattr(Trainer, "_train_step", corrupt)
    out = tmp_path / "runs"
    out.mkdir()
    refused(capsys, ["train", *TINY, "--steps", "2", "--out", str(out), "--name", "r"], "left_0001.png: truncated PNG")
    assert list(out.iterdir()) == []


@pytest.fixture(scope="module")
def two_step_run(tmp_path_factory):
    """A finished 2-step run (its folder) and the checkpoint of another variant."""
    root = tmp_path_factory.mktemp("resume")
    assert main(["train", *TINY, "--steps", "2", "--checkpoint-every", "1", "--out", str(root), "--name", "r"]) == 0
    other = ninet.save_checkpoint(root / "ndp.safetensors", ninet.create_model("ndp", width=0.125))
    return root / "r", other


@pytest.mark.parametrize(
    "extra, fragments",
    [
        (["--variant", "ndp"], ["--variant", "keeps the config it started with"]),
        (["--init", "{other}"], ["--init"]),
        (["--variant", "ndp", "--lr", "0.1", "--steps", "5"], ["drop --variant, --lr (only --steps"]),
        (["--steps", "1"], ["already at step 2", "not steps to add", "more than 2"]),
    ],
)
def test_a_resume_that_cannot_mean_what_it_says_is_refused(two_step_run, capsys, extra, fragments):
    run, other = two_step_run
    before = snapshot(run)
    extra = [e.format(other=other) for e in extra]
    refused(capsys, ["train", "--resume", str(run), *extra], *fragments)
    assert snapshot(run) == before


def test_finetune_checks_its_options_and_out_before_training(tmp_path, capsys, fixtures):
    start = ninet.save_checkpoint(tmp_path / "start.safetensors", ninet.create_model("arl-ndp", width=0.125))
    file = tmp_path / "file"
    file.write_text("x")
    base = ["finetune", "--from", str(start), "--kitti2015", str(fixtures / "kitti2015"), "--precision", "fp32", "--device", "cpu"]
    before = snapshot(tmp_path)
    out = str(tmp_path / "runs")
    refused(capsys, [*base, "--steps", "0", "--out", out], "--steps", "≥ 1")
    refused(capsys, [*base, "--batch-size", "0", "--out", out], "--batch-size")
    refused(capsys, [*base, "--crop", "abc", "--out", out], "--crop", "not HxW")
    refused(capsys, [*base, "--epochs", "nan", "--out", out], "--epochs")
    refused(capsys, [*base, "--steps", "1", "--out", str(file)], f"--out {file}", "is a file")
    assert snapshot(tmp_path) == before


def test_ablate_refuses_a_budget_below_a_finished_variant_and_changes_nothing(tmp_path, capsys):
    out = tmp_path / "ablation"
    assert main(["train", *TINY, "--variant", "baseline", "--steps", "2", "--out", str(out), "--name", "baseline"]) == 0
    capsys.readouterr()
    before = snapshot(tmp_path)
    ablate = ["ablate", "--variants", "baseline", "--width", "0.125", "--crop", "64x128", "--batch-size", "1", "--out", str(out)]
    refused(capsys, [*ablate, "--budget", "1"], "--budget 1", "already at step 2", "at least 2")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--crop", "96x128"], ["--crop", "multiples of 64"]),
        (["--crop", "abc"], ["--crop", "not HxW"]),
        (["--out", "{file}"], ["--out {file}", "is a file"]),
        (["--table", "{file}/t.md"], ["{file}", "is a file"]),
    ],
)
def test_ablate_checks_its_options_and_outputs_before_training(tmp_path, capsys, args, fragments):
    file = tmp_path / "file"
    file.write_text("x")
    before = snapshot(tmp_path)
    args = [a.format(file=file) for a in args]
    fragments = [f.format(file=file) for f in fragments]
    out = [] if "--out" in args else ["--out", str(tmp_path / "ablation")]
    refused(capsys, ["ablate", "--variants", "baseline", "--budget", "1", *out, *args], *fragments)
    assert snapshot(tmp_path) == before


def test_init_without_variant_trains_the_checkpoints_own_architecture(tmp_path, capsys):
    """``--init W`` alone builds the model W describes, old defaults included (the bundled model's case)."""
    legacy = ninet.create_model("baseline", width=0.125, deformable_hourglass=True, attention_map="channel")
    weights = ninet.save_checkpoint(tmp_path / "old.safetensors", legacy)
    out = tmp_path / "runs"
    args = [a for a in TINY if a not in ("--width", "0.125")]
    assert main(["train", *args, "--steps", "1", "--init", str(weights), "--out", str(out), "--name", "r"]) == 0, capsys.readouterr().err
    config = json.loads((out / "r" / "config.json").read_text())["train"]["model"]
    assert (config["name"], config["width"], config["deformable_hourglass"]) == ("baseline", 0.125, True)


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--select", "bad9"], ["--select must be one of bad2, epe"]),
        (["--set", "affinity_normalisation"], ["--set 'affinity_normalisation'", "KEY=VALUE"]),
        (["--set", "no_such_option=1"], ["unknown option(s) no_such_option"]),
        (["--set", "propagation_clamp=3"], ["propagation_clamp must be bool"]),
        (["--set", "affinity_normalisation=literal"], ["affinity_normalisation must be one of paper, nlspn"]),
        (["--val", "synth:2@64x128@val", "--val", "sceneflow:/no/such/val"], ["/no/such/val", "not a folder"]),
        (["--loss", "photometrik=1"], ["--loss photometrik: not a loss weight", "photometric"]),
        (["--loss", "smoothness=-1"], ["--loss smoothness=-1: needs a number ≥ 0"]),
        (["--loss", "smoothness"], ["--loss 'smoothness'", "KEY=VALUE"]),
        (["--augment", "blurr=0.3"], ["--augment blurr: unknown augmentation", "vertical_shift"]),
        (["--augment", "jpeg=1.5"], ["--augment jpeg=1.5: a probability"]),
    ],
)
def test_bad_validation_and_model_options_are_one_line(tmp_path, capsys, args, fragments):
    out = tmp_path / "runs"
    refused(capsys, ["train", *TINY, "--steps", "1", *args, "--out", str(out), "--name", "r"], *fragments)
    assert not out.exists()


def test_set_changes_the_model_the_run_trains_and_records(tmp_path, capsys):
    out = tmp_path / "runs"
    args = ["train", *TINY, "--steps", "1", "--set", "propagation_clamp=false", "--set", "affinity_gamma=0.25",
            "--loss", "photometric=0.5", "--loss", "smoothness=0.1", "--augment", "jpeg=0.5", "--augment", "blur_sigma=0.5,1.5",
            "--val", "synth:2@64x128@val", "--val", "synth:2@64x128@seed=3", "--out", str(out), "--name", "r"]  # fmt: skip
    assert main(args) == 0, capsys.readouterr().err
    saved = json.loads((out / "r" / "config.json").read_text())["train"]
    assert saved["loss"] == {"photometric": 0.5, "smoothness": 0.1}
    assert saved["augment"] == {"jpeg": 0.5, "blur_sigma": "0.5,1.5"}  # as typed; Augment.with_overrides reads it
    logged = [json.loads(line) for line in (out / "r" / "metrics.jsonl").read_text().splitlines()]
    assert "photometric" in logged[0] and "smoothness" in logged[0], logged[0]
    assert saved["model"]["propagation_clamp"] is False and saved["model"]["affinity_gamma"] == 0.25
    assert saved["val"] == ["synth:2@64x128@val", "synth:2@64x128@seed=3"] and saved["select"] == "bad2"
    printed = capsys.readouterr()
    assert "best val bad-2" in printed.out and "synth:2@64x128@seed=3: EPE" in printed.out + printed.err


def test_a_test_folder_as_validation_is_warned_about(tmp_path, capsys):
    folder = tmp_path / "kitti2015"
    folder.mkdir()
    code = main(["train", *TINY, "--steps", "1", "--val", f"kitti2015:{folder}@training", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "warning:" in err and "'kitti2015' is a test folder" in err
