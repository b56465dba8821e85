"""scripts/trials.py: which runs count as finished, the best row by mean bad-2, and the table against the baseline."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def trials():
    spec = importlib.util.spec_from_file_location("trials", ROOT / "scripts" / "trials.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(folder: Path, steps: int, vals: list[tuple[int, float, float]], best=True):
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"train": {"steps": steps}}))
    rows = [{"step": 10, "loss": 1.0, "samples_per_s": s} for s in (0.3, 0.4, 0.5)]
    for step, bad2, epe in vals:
        sets = {"middlebury2005_2006": {"bad2": bad2 + 5, "epe": epe + 1}, "drivingstereo": {"bad2": bad2 - 5, "epe": epe - 1}}
        rows.append({"step": step, "split": "val", "bad2": bad2, "epe": epe, "sets": sets})
    (folder / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    if best:
        (folder / "best.safetensors").write_bytes(b"")


def test_finished_runs_and_their_best_row(trials, tmp_path):
    _run(tmp_path / "baseline", 100, [(50, 60.0, 5.0), (100, 58.0, 5.5)])
    _run(tmp_path / "jpeg", 100, [(50, 57.0, 4.8), (100, 59.0, 4.9)])
    _run(tmp_path / "blur", 100, [(50, 57.0, 4.8)])  # stopped before its last step
    _run(tmp_path / "noise", 100, [(100, 50.0, 4.0)], best=False)
    assert trials.read_run(tmp_path / "blur") is None and trials.read_run(tmp_path / "noise") is None
    base = trials.read_run(tmp_path / "baseline")
    assert base["best"]["step"] == 100 and base["speed"] == 0.4
    results = {name: trials.read_run(tmp_path / name) for name in ("baseline", "jpeg")}
    lines = trials.table(results, 100).splitlines()
    assert lines[2].startswith("| baseline |") and "| 100 | 58.00 |  | 5.50 | 63.0 / 6.50 | 53.0 / 4.50 |" in lines[2]
    assert lines[3].startswith("| jpeg |") and "| 50 | 57.00 | -1.00 | 4.80 |" in lines[3]


def test_every_trial_is_one_adapt_command(trials, tmp_path):
    import argparse

    args = argparse.Namespace(from_="m.safetensors", proxies="P", fixtures="/f", steps=100, val_every=50,
                              precision="fp32", seed=0, out=tmp_path)  # fmt: skip
    for name in trials.TRIALS:
        command = trials.adapt_args(args, name)
        assert command[:2] == ["ninet", "adapt"] and command[command.index("--name") + 1] == name
        assert command[command.index("--steps") + 1] == "100" and command[command.index("--mix") + 1].endswith("@0.3")
    assert "@objects=10:30@0.3" in trials.adapt_args(args, "objects")[trials.adapt_args(args, "objects").index("--mix") + 1]
