"""The moving average of the weights: the ramped decay by hand, the swap, and a run that validates,
checkpoints and resumes it exactly."""

import json

import pytest
import torch
from torch import nn

import ninet
import ninet.train
from ninet.errors import CheckpointError, ConfigError
from ninet.train import TrainConfig, Trainer
from ninet.train.ema import WeightAverage
from ninet.train.run_dir import BEST, LAST, STATE
from ninet.train.state import load_training_state
from tests.train.test_trainer import poison_the_second_loss, tiny


def _small():
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(2, 3), nn.BatchNorm1d(3))


def _set(model, value):
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(value)
        model[1].running_mean.fill_(value)
        model[1].num_batches_tracked.fill_(int(value * 10))


def test_the_average_follows_the_ramped_decay_by_hand():
    model = _small()
    _set(model, 1.0)
    average = WeightAverage(model, decay=0.9)  # θ̄_0 = 1
    _set(model, 2.0)
    average.update(model)  # β_0 = min(0.9, 1/10) = 0.1: 0.1·1 + 0.9·2 = 1.9
    _set(model, 4.0)
    average.update(model)  # β_1 = min(0.9, 2/11): (2/11)·1.9 + (9/11)·4 = 3.6181…
    expected = 2 / 11 * 1.9 + 9 / 11 * 4.0
    w = average.weights
    assert torch.allclose(w["0.weight"], torch.full((3, 2), expected))
    assert torch.allclose(w["1.bias"], torch.full((3,), expected))
    assert torch.allclose(w["1.running_mean"], torch.full((3,), expected))  # BatchNorm statistics are averaged too
    assert int(w["1.num_batches_tracked"]) == 40  # integers are copied, not averaged
    assert average.updates == 2 and average.rate() == pytest.approx(3 / 12)


def test_a_small_decay_caps_the_ramp():
    model = _small()
    _set(model, 0.0)
    average = WeightAverage(model, decay=0.05)
    _set(model, 1.0)
    average.update(model)  # β = min(0.05, 0.1) = 0.05
    assert torch.allclose(average.weights["0.bias"], torch.full((3,), 0.95))


def test_applied_holds_the_average_inside_the_block_and_the_own_weights_after_it():
    model = _small()
    _set(model, 1.0)
    average = WeightAverage(model, decay=0.5)
    _set(model, 3.0)
    average.update(model)  # β_0 = 0.1: 2.8
    with average.applied(model) as inside:
        assert torch.allclose(inside[0].weight, torch.full((3, 2), 2.8))
    assert torch.equal(model[0].weight, torch.full((3, 2), 3.0))
    with pytest.raises(RuntimeError, match="boom"), average.applied(model):
        raise RuntimeError("boom")
    assert torch.equal(model[0].weight, torch.full((3, 2), 3.0))  # restored on an error too


def test_a_state_round_trips_and_a_foreign_one_is_refused():
    model = _small()
    average = WeightAverage(model, decay=0.9)
    _set(model, 2.0)
    average.update(model)
    again = WeightAverage(_small(), decay=0.9)
    again.load_state_dict(average.state_dict())
    assert again.updates == 1 and all(torch.equal(again.weights[k], v) for k, v in average.weights.items())
    with pytest.raises(CheckpointError, match="does not match"):
        WeightAverage(nn.Linear(2, 3), decay=0.9).load_state_dict(average.state_dict())
    with pytest.raises(ConfigError, match="--ema"):
        WeightAverage(model, decay=1.0)


@pytest.mark.parametrize("decay", [-0.1, 1.0, True])
def test_the_config_refuses_a_decay_outside_0_1(decay):
    with pytest.raises(ConfigError, match="--ema"):
        TrainConfig(model=ninet.get_config("arl-ndp", width=0.125), ema=decay)


def _start(tmp_path):
    start = tmp_path / "start.safetensors"
    torch.manual_seed(0)
    ninet.save_checkpoint(start, ninet.create_model("arl-ndp", width=0.125, max_disp=64))
    return start


def test_a_run_checkpoints_the_average_of_its_plain_steps(tmp_path):
    """The reference: a run without the average, its weights after every step, averaged here by the formula."""
    start = _start(tmp_path)
    every_step = dict(checkpoint_every=1, keep_checkpoints=5)
    plain = Trainer(tiny(tmp_path, steps=3, init_checkpoint=str(start), name="plain", **every_step)).fit()
    steps = [ninet.checkpoint.read_tensors(start)] + [
        ninet.checkpoint.read_tensors(plain.run_dir / "checkpoints" / f"step-{i:08d}.safetensors") for i in (1, 2, 3)
    ]
    averaged = Trainer(tiny(tmp_path, steps=3, init_checkpoint=str(start), ema=0.5, name="ema")).fit()
    got = ninet.checkpoint.read_tensors(averaged.run_dir / LAST)
    state = load_training_state(averaged.run_dir / STATE)
    floats = [k for k, v in steps[0].items() if v.is_floating_point()]
    for key in floats:
        expected = steps[0][key].double()
        for t, step in enumerate(steps[1:]):
            beta = min(0.5, (1 + t) / (10 + t))
            expected = beta * expected + (1 - beta) * step[key].double()
        assert torch.allclose(got[key].double(), expected, rtol=1e-5, atol=1e-6), key
    # the training state keeps the weights being trained, which are the plain run's
    assert all(torch.equal(state["model"][k], steps[3][k]) for k in floats)
    moved = [k for k in floats if not torch.allclose(steps[3][k], got[k], atol=1e-7)]
    assert moved  # the checkpoint is the average, not the last step
    rows = lambda run: [json.loads(line) for line in (run.run_dir / "metrics.jsonl").read_text().splitlines()]  # noqa: E731
    losses = lambda run: [r["loss"] for r in rows(run) if "loss" in r]  # noqa: E731
    last_val = lambda run: [r for r in rows(run) if r.get("split") == "val"][-1]  # noqa: E731
    assert losses(averaged) == losses(plain)  # the training itself is unchanged
    assert last_val(averaged)["epe"] != last_val(plain)["epe"]  # validation scored the average
    best = ninet.checkpoint.read_tensors(averaged.run_dir / BEST)  # the one validation, at step 3: best is the average
    assert all(torch.equal(best[k], got[k]) for k in got)


def test_a_skipped_step_leaves_the_average_alone(tmp_path, monkeypatch):
    poison_the_second_loss(monkeypatch)
    result = Trainer(tiny(tmp_path, steps=3, ema=0.9)).fit()
    assert result.skipped_steps == 1
    state = load_training_state(result.run_dir / STATE)
    assert state["ema"]["updates"] == 2
    assert all(torch.isfinite(v).all() for v in state["ema"]["weights"].values() if v.is_floating_point())


def test_frozen_statistics_stay_exactly_as_the_checkpoint_brought_them(tmp_path):
    start = _start(tmp_path)
    run = Trainer(tiny(tmp_path, steps=2, init_checkpoint=str(start), freeze_bn=True, ema=0.9)).fit()
    before, after = ninet.checkpoint.read_tensors(start), ninet.checkpoint.read_tensors(run.run_dir / LAST)
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    assert stats and all(torch.equal(after[k], before[k]) for k in stats)  # θ̄ = θ = c stays c, bit for bit


def test_a_resumed_run_continues_the_average_exactly(tmp_path):
    start = _start(tmp_path)
    config = lambda sub: tiny(tmp_path / sub, steps=6, init_checkpoint=str(start), ema=0.8)  # noqa: E731
    straight = Trainer(config("a")).fit()
    interrupted = Trainer(config("b"))
    interrupted.events.stepped = lambda row: setattr(interrupted, "stop_requested", row["step"] >= 3)
    first = interrupted.fit()
    assert first.status == "interrupted" and first.step == 3
    resumed = ninet.train.run(first.run_dir)
    a, b = ninet.checkpoint.read_tensors(straight.run_dir / LAST), ninet.checkpoint.read_tensors(resumed.run_dir / LAST)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert load_training_state(resumed.run_dir / STATE)["ema"]["updates"] == 6
