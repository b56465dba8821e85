"""What ``ninet train`` shows while it runs, what ``--help`` says the defaults are, and its start-up cost."""

import re
import subprocess
import sys

import pytest

import ninet_cli.train
from ninet.train.config import DEFAULT_STEPS, PRESETS, TrainConfig
from ninet_cli._progress import TrainingProgress
from ninet_cli.main import main
from tests.cli.test_train_input import TINY

PLAIN_LINE = re.compile(r"^step (\d+)/(\d+)  loss \d+\.\d{3}  epe \d+\.\d{2} px  lr \d\.\de-\d\d  [\d.]+ samples/s  eta \d+:\d\d:\d\d$")


def test_piped_output_is_one_plain_line_per_log_interval(tmp_path, capsys):
    assert main(["train", *TINY, "--steps", "3", "--log-every", "2", "--out", str(tmp_path), "--name", "r"]) == 0
    out = capsys.readouterr().out
    lines = [line for line in out.splitlines() if PLAIN_LINE.match(line)]
    assert [PLAIN_LINE.match(line).groups() for line in lines] == [("2", "3"), ("3", "3")]  # every 2nd step, and the last
    assert "━" not in out and "…" not in out  # no bar drawn into the pipe
    assert "3 steps from 0" in out and "1 process," in out and "done: 3 steps," in out


def test_one_step_is_singular(tmp_path, capsys):
    assert main(["train", *TINY, "--steps", "1", "--out", str(tmp_path), "--name", "r"]) == 0
    out = capsys.readouterr().out
    assert "1 step from 0" in out and "done: 1 step," in out and "1 steps" not in out


def test_the_bar_advances_every_step_not_every_log_interval():
    progress = TrainingProgress(plain=False)
    progress.started({"run_dir": "runs/r", "total_steps": 200, "start_step": 0, "normal_steps": 0, "train_pairs": 8,
                      "effective_batch": 4, "world_size": 1, "device": "cpu", "precision": "fp32"})  # fmt: skip
    try:
        for step in range(1, 5):
            progress.advanced(step)
        assert progress.progress.tasks[0].completed == 4
    finally:
        progress.close()


def _help_default(text: str, option: str) -> str:
    flat = re.sub(r"[│\s]+", " ", text)  # the help table wraps cells across lines
    match = re.search(re.escape(option) + r" .*?\[default: ([^\]]+?) ?\]", flat)
    assert match, option
    return match.group(1).replace(" ", "")


def test_help_shows_the_defaults_the_config_uses(capsys):
    assert main(["train", "--help"]) == 0
    text = capsys.readouterr().out
    defaults = TrainConfig()
    assert int(_help_default(text, "--batch-size")) == defaults.batch_size
    assert tuple(map(int, _help_default(text, "--crop").split("x"))) == defaults.crop
    assert float(_help_default(text, "--lr")) == defaults.lr
    assert int(_help_default(text, "--steps")) == DEFAULT_STEPS


@pytest.fixture
def started(monkeypatch):
    """The jobs ``ninet train`` would start (nothing is trained)."""
    jobs = []
    monkeypatch.setattr(ninet_cli.train, "run_training", lambda job, steps=None: jobs.append(job) or 0)
    return jobs


@pytest.mark.parametrize(
    "args, expected",
    [
        ([], {"steps": DEFAULT_STEPS, "epochs": None, "batch_size": 4, "crop": (256, 512), "lr": 1e-3}),
        (["--epochs", "2"], {"steps": None, "epochs": 2.0}),
        (["--preset", "sceneflow"], {"steps": None, **PRESETS["sceneflow"]}),
        (["--preset", "sceneflow", "--batch-size", "2", "--steps", "50"], {"steps": 50, "epochs": None, "batch_size": 2,
                                                                          "crop": PRESETS["sceneflow"]["crop"]}),
    ],
)  # fmt: skip
def test_the_run_length_and_the_preset_values(started, args, expected):
    assert main(["train", *args]) == 0
    (config,) = started
    assert {key: getattr(config, key) for key in expected} == expected


def test_the_cli_modules_do_not_import_torch():
    code = "import sys, ninet_cli.train, ninet_cli.finetune, ninet_cli.ablate; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "False", result.stderr
