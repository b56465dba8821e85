"""scripts/trials.py: which runs count as finished, their scores on the whole validation sets, and the table against the baseline."""

import json
from pathlib import Path

import pytest

from tests.scripts import load_script


@pytest.fixture(scope="module")
def trials():
    return load_script("trials")


def _run(folder: Path, steps: int, vals: list[tuple[int, float, float]], best=True):
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"train": {"steps": steps}}))
    rows = [{"step": 10, "loss": 1.0, "samples_per_s": s} for s in (0.3, 0.4, 0.5)]
    for step, bad2, epe in vals:
        sets = {"middlebury2005_2006": {"bad2": bad2 + 5, "epe": epe + 1}, "drivingstereo": {"bad2": bad2 - 5, "epe": epe - 1}}
        rows.append({"step": step, "split": "val", "bad2": bad2, "epe": epe, "sets": sets})
    (folder / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    if best:
        (folder / "last.safetensors").write_bytes(b"")


class _Report:
    def __init__(self, bad2, epe, pairs):
        self.row = {"bad2": bad2, "epe": epe, "images": pairs}

    def to_json(self):
        return self.row


def test_finished_runs_their_scores_and_the_table(trials, tmp_path):
    _run(tmp_path / "baseline", 100, [(50, 60.0, 5.0), (100, 58.0, 5.5)])
    _run(tmp_path / "jpeg", 100, [(50, 57.0, 4.8), (100, 59.0, 4.9)])
    _run(tmp_path / "blur", 100, [(50, 57.0, 4.8)])  # stopped before its last step
    _run(tmp_path / "noise", 100, [(100, 50.0, 4.0)], best=False)  # no last checkpoint
    assert trials.read_run(tmp_path / "blur") is None and trials.read_run(tmp_path / "noise") is None
    base = trials.read_run(tmp_path / "baseline")
    assert base["best"]["step"] == 100 and base["last"]["step"] == 100 and base["speed"] == 0.4

    # every validation set once per checkpoint, the unweighted mean over the sets, cached and read again
    calls = []
    numbers = {("baseline", "middlebury2005_2006"): (60.0, 6.0, 26), ("baseline", "drivingstereo"): (40.0, 3.0, 10),
               ("jpeg", "middlebury2005_2006"): (57.0, 5.0, 26), ("jpeg", "drivingstereo"): (41.0, 3.5, 10)}  # fmt: skip

    def evaluate(spec, checkpoint, **kwargs):
        label = "drivingstereo" if spec.startswith("drivingstereo:") else "middlebury2005_2006"
        assert spec.endswith(f"/f/{label}") and kwargs["precision"] == "fp32"
        calls.append((Path(checkpoint).parent.name, label))
        return _Report(*numbers[calls[-1]])

    scores = {name: trials.score(tmp_path / name / "last.safetensors", Path("/f"), tmp_path / name / "v.json", evaluate)
              for name in ("baseline", "jpeg")}  # fmt: skip
    assert scores["baseline"]["bad2"] == 50.0 and scores["baseline"]["epe"] == 4.5 and scores["jpeg"]["bad2"] == 49.0
    again = trials.score(tmp_path / "jpeg" / "last.safetensors", Path("/f"), tmp_path / "jpeg" / "v.json", None)
    assert again == scores["jpeg"] and len(calls) == 4  # the cache answered: no evaluation
    (tmp_path / "jpeg" / "last.safetensors").write_bytes(b"a newer checkpoint")  # resumed further: scored again
    trials.score(tmp_path / "jpeg" / "last.safetensors", Path("/f"), tmp_path / "jpeg" / "v.json", evaluate)
    assert len(calls) == 6

    runs = {name: trials.read_run(tmp_path / name) for name in ("baseline", "jpeg")}
    start = {"bad2": 53.0, "epe": 5.0, "sets": {"middlebury2005_2006": {"bad2": 61.0, "epe": 6.0, "pairs": 26},
                                                "drivingstereo": {"bad2": 45.0, "epe": 4.0, "pairs": 10}}}  # fmt: skip
    lines = trials.table(scores, runs, 100, start).splitlines()
    assert "26 + 10 pairs, step 100" in lines[0]
    assert lines[2].startswith("| (start) |") and lines[2].endswith("| 53.00 | | 5.00 | 61.0 / 6.00 | 45.0 / 4.00 | |")
    assert lines[3].startswith("| baseline |") and lines[3].endswith("| 50.00 |  | 4.50 | 60.0 / 6.00 | 40.0 / 3.00 | 100, 58.0 |")
    floor = trials.table({"ndp-floor": scores["jpeg"]}, {"ndp-floor": runs["jpeg"]}, 100).splitlines()[2]
    assert floor.count(" | ") == 7 and "Σ\\|a c\\|" in floor  # a | in a description does not split the row
    assert lines[4].startswith("| jpeg |") and lines[4].endswith("| 49.00 | -1.00 | 4.25 | 57.0 / 5.00 | 41.0 / 3.50 | 50, 57.0 |")


def test_every_trial_is_one_adapt_command(trials, tmp_path):
    import argparse

    args = argparse.Namespace(from_="m.safetensors", proxies="P", fixtures="/f", steps=100, val_every=50,
                              precision="fp32", seed=0, out=tmp_path)  # fmt: skip
    for name in trials.TRIALS:
        command = trials.adapt_args(args, name)
        assert command[:2] == ["ninet", "adapt"] and command[command.index("--name") + 1] == name
        assert command[command.index("--steps") + 1] == "100" and command[command.index("--mix") + 1].endswith(
            "@0.6" if name == "mix-0.6" else "@0.1" if name in ("mix-0.1", "mix-0.1-seed1", "combined") else "@0.3"
        )
    seed1 = trials.adapt_args(args, "baseline-seed1")
    assert seed1.count("--seed") == 1 and seed1[seed1.index("--seed") + 1] == "1"
    floor = trials.adapt_args(args, "ndp-floor")
    assert floor[floor.index("--set") + 1] == "affinity_normalisation=nlspn"
    assert "@objects=10:30@0.3" in trials.adapt_args(args, "objects")[trials.adapt_args(args, "objects").index("--mix") + 1]
