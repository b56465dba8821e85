"""NaN containment: bad batches (NaN/inf images or ground truth, an overflowing loss) never reach the weights.

Each bad step is checked against the state right before it: weights, optimiser state and
BatchNorm statistics must be bitwise unchanged, the step counted in metrics.jsonl with its
reason. K bad steps in a row stop the run with exit code 3 and its last good checkpoint.
"""

from __future__ import annotations

import json

import pytest
import torch

import ninet.train.trainer as trainer_module
from ninet.checkpoint import read_tensors
from ninet.train import Trainer
from ninet.train.manifest import CheckpointStore
from tests.conftest import SOAK
from tests.train.test_trainer import tiny

KINDS = ("image-nan", "disparity-inf", "normals-nan", "loss-overflow")


def _poison(batch, kind: str) -> None:
    if kind == "image-nan":
        batch.left[0, 1, 3, 5] = float("nan")
    elif kind == "disparity-inf":
        b, c, y, x = torch.nonzero(batch.valid)[7]
        batch.disparity[b, c, y, x] = float("inf")
    elif kind == "normals-nan":
        y, x = torch.nonzero(batch.normal_valid[0, 0])[0]
        batch.normals[0, 2, y, x] = float("nan")


def _snapshot(trainer: Trainer):
    """Weights, BatchNorm buffers and Adam's moments and step counts (not the lr: the schedule sets it per step)."""
    state = {k: v.detach().clone() for k, v in trainer.model.state_dict().items()}
    moments = [t.clone() for s in trainer.optimizer.state.values() for t in s.values() if torch.is_tensor(t)]
    return state, moments


def _same(a, b) -> bool:
    return (a[0].keys() == b[0].keys() and all(torch.equal(a[0][k], b[0][k]) for k in a[0])
            and len(a[1]) == len(b[1]) and all(torch.equal(x, y) for x, y in zip(a[1], b[1])))  # fmt: skip


def run_with_bad_batches(tmp_path, monkeypatch, steps: int, bad: dict[int, str], **config):
    """Train ``steps`` steps, poisoning step s (1-based) as ``bad[s]``; returns (result, checks)."""
    real_loss = trainer_module.NINetLoss.forward
    current = {"step": 0}

    def loss(self, output, batch):
        terms = real_loss(self, output, batch)
        if bad.get(current["step"]) == "loss-overflow":
            terms.total = terms.total * 1e38 * 1e38  # overflows float32 to inf
        return terms

    monkeypatch.setattr(trainer_module.NINetLoss, "forward", loss)
    trainer = Trainer(tiny(tmp_path, steps=steps, **config))
    real_step, checks = trainer._train_step, []

    def step(batch):
        current["step"] = trainer.step + 1
        kind = bad.get(current["step"])
        if kind:
            _poison(batch, kind)
            before = _snapshot(trainer)
        row = real_step(batch)
        if kind:
            checks.append((current["step"], kind, row is None, _same(before, _snapshot(trainer))))
        return row

    trainer._train_step = step
    return trainer, trainer.fit(), checks


def _skips(run) -> list[dict]:
    return [r for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if r.get("event") == "skipped"]


def test_each_kind_of_bad_batch_is_skipped_counted_and_leaves_no_trace(tmp_path, monkeypatch):
    bad = {2: "image-nan", 4: "disparity-inf", 5: "normals-nan", 7: "loss-overflow"}
    _, result, checks = run_with_bad_batches(tmp_path, monkeypatch, 8, bad, variant="r")
    assert result.status == "completed" and result.skipped_steps == 4
    assert [(s, k) for s, k, _, _ in checks] == sorted(bad.items())
    assert all(skipped and unchanged for _, _, skipped, unchanged in checks), checks
    reasons = {r["step"]: r["reason"] for r in _skips(result.run_dir)}
    assert reasons == {2: "non-finite image values", 4: "non-finite ground-truth disparity",
                       5: "non-finite ground-truth normals", 7: "non-finite loss"}  # fmt: skip
    assert all(torch.isfinite(v).all() for v in read_tensors(result.run_dir / "last.safetensors").values() if v.is_floating_point())


def test_values_outside_the_valid_mask_are_not_bad(tmp_path, monkeypatch):
    """A NaN where the ground truth is marked invalid (KITTI's holes, an occluded pixel) is an ordinary step."""
    trainer = Trainer(tiny(tmp_path, steps=2))
    real_step, rows = trainer._train_step, []

    def step(batch):
        batch.valid[0, 0, :4] = False
        batch.disparity[0, 0, :4] = float("nan")
        rows.append(real_step(batch))
        return rows[-1]

    trainer._train_step = step
    result = trainer.fit()
    assert result.skipped_steps == 0 and all(r is not None and r["loss"] == r["loss"] for r in rows)


@pytest.mark.slow
def test_scattered_bad_batches_over_a_long_run(tmp_path, monkeypatch):
    """Three bad batches scattered over 40 steps (NINET_SOAK=1: 300, 1 % of the steps)."""
    steps = 300 if SOAK else 40
    bad = {37 * steps // 300: "image-nan", 151 * steps // 300: "disparity-inf", 262 * steps // 300: "loss-overflow"}
    _, result, checks = run_with_bad_batches(tmp_path, monkeypatch, steps, bad, data="synth:64@64x128", variant="r")
    assert result.status == "completed" and result.step == steps and result.skipped_steps == 3
    assert all(skipped and unchanged for _, _, skipped, unchanged in checks) and len(checks) == 3
    assert sorted(r["step"] for r in _skips(result.run_dir)) == sorted(bad)


def test_consecutive_bad_steps_stop_with_exit_code_3_and_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    from ninet_cli.main import main

    real_loss = trainer_module.NINetLoss.forward
    calls = {"n": 0}

    def loss(self, output, batch):
        calls["n"] += 1
        terms = real_loss(self, output, batch)
        if calls["n"] > 2:  # steps 1 and 2 are good, every later one overflows
            terms.total = terms.total * float("inf")
        return terms

    monkeypatch.setattr(trainer_module.NINetLoss, "forward", loss)
    args = ["train", "--variant", "r", "--width", "0.125", "--data", "synth:16@64x128", "--crop", "64x128",
            "--batch-size", "2", "--precision", "fp32", "--device", "cpu", "--steps", "8", "--checkpoint-every", "1",
            "--max-bad-steps", "3", "--out", str(tmp_path), "--name", "run"]  # fmt: skip
    assert main(args) == 3
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "3 consecutive bad steps" in err[0] and "last good checkpoint: step 4" in err[0], err
    run, store = tmp_path / "run", CheckpointStore(tmp_path / "run")
    assert store.newest().step == 4 and [s["step"] for s in _skips(run)] == [3, 4, 5]
    # the checkpoints written after bad steps 3 and 4 hold the same weights: nothing bad reached them
    a, b = read_tensors(store.paths(3)["weights"]), read_tensors(store.paths(4)["weights"])
    assert all(torch.equal(a[k], b[k]) and torch.isfinite(a[k].float()).all() for k in a)
