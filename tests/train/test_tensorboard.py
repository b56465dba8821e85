"""A tiny training run's TensorBoard events hold the scalars of its metrics.jsonl (ninet.train.run_dir)."""

import json

import numpy as np
import pytest

from ninet_cli.main import main
from tests.cli.test_train import TINY

event_accumulator = pytest.importorskip(
    "tensorboard.backend.event_processing.event_accumulator",
    reason="tensorboard is not installed (pip install 'ninet[tensorboard]')",
)


def test_two_steps_write_events_equal_to_metrics_jsonl(tmp_path, capsys):
    assert main(["train", "--variant", "ndp", "--steps", "2", *TINY, "--out", str(tmp_path), "--name", "r"]) == 0
    run = tmp_path / "r"
    events = sorted((run / "tensorboard").glob("events.out.tfevents.*"))
    assert events, f"no event file in {run / 'tensorboard'}"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    # the reference: every numeric field of metrics.jsonl but the step, as "<split>/<key>" → {step: value}
    expected: dict[str, dict[int, float]] = {}
    for row in rows:
        for key, value in row.items():
            if isinstance(value, (int, float)) and key != "step":
                expected.setdefault(f"{row.get('split', 'train')}/{key}", {})[row["step"]] = float(value)
    assert {"train/loss", "train/epe", "train/lr"} <= set(expected), sorted(expected)
    assert sorted(expected["train/loss"]) == [2]  # logged at the last step

    accumulator = event_accumulator.EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    assert set(expected) <= tags, sorted(set(expected) - tags)
    for tag, by_step in expected.items():
        logged = {event.step: event.value for event in accumulator.Scalars(tag)}
        assert sorted(logged) == sorted(by_step), tag
        steps = sorted(by_step)
        # TensorBoard stores scalars as float32
        np.testing.assert_allclose([logged[s] for s in steps], [by_step[s] for s in steps], rtol=1e-6, err_msg=tag)
