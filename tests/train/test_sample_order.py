"""Resume at the first, a middle and the last batch of an epoch, with 0 and 2 data workers: the
sequence of (epoch, index) draws in samples.jsonl equals the uninterrupted run's, each epoch a
permutation of the data (no duplicate, no drop)."""

from __future__ import annotations

import json

import pytest
import torch

from ninet.checkpoint import read_tensors
from ninet.train import TrainConfig, Trainer
from ninet.train.run_dir import LAST, SAMPLES
from ninet.train.sampler import ResumableSampler
from tests.train.test_trainer import tiny

PAIRS, BATCH = 12, 2  # 6 batches an epoch
STEPS = 12  # two epochs
OPTIONS = dict(variant="r", data=f"synth:{PAIRS}@64x128", steps=STEPS, batch_size=BATCH, checkpoint_every=100)


def draws(run) -> list[tuple[int, list]]:
    return [(r["step"], r["items"]) for r in map(json.loads, (run / SAMPLES).read_text().splitlines())]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    result = Trainer(tiny(tmp_path_factory.mktemp("straight"), **OPTIONS)).fit()
    return draws(result.run_dir), read_tensors(result.run_dir / LAST)


def test_the_uninterrupted_draws_are_the_samplers_epochs(reference):
    sequence, _ = reference
    assert [s for s, _ in sequence] == list(range(1, STEPS + 1))
    sampler = ResumableSampler(PAIRS, BATCH)
    expected = [[e, i] for e in range(2) for i in sampler.epoch_order(e)]
    assert [item for _, items in sequence for item in items] == expected
    for epoch in range(2):
        assert sorted(i for _, items in sequence for e, i in items if e == epoch) == list(range(PAIRS))


@pytest.mark.parametrize(
    "workers, stop_after",
    [(0, 6), (0, 11), (2, 8)],
    ids=["first-batch-0", "last-batch-0", "middle-batch-2"],
)  # worker processes once: they change where samples are made, not which
def test_resume_draws_exactly_the_uninterrupted_sequence(tmp_path, reference, workers, stop_after):
    first = Trainer(tiny(tmp_path, workers=workers, **OPTIONS))
    first.events.stepped = lambda row: setattr(first, "stop_requested", row["step"] >= stop_after)
    assert first.fit().step == stop_after  # resumes at batch stop_after % 6 of epoch stop_after // 6
    resumed = Trainer(TrainConfig.load(first.run.path / "config.json"), run_path=first.run.path, resume=True).fit()
    assert resumed.status == "completed"
    sequence, weights = reference
    assert draws(first.run.path) == sequence
    got = read_tensors(first.run.path / LAST)
    assert all(torch.equal(got[k], weights[k]) for k in weights)
