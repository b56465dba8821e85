"""The training loop on tiny synthetic data: every variant trains, runs resume exactly, bad steps never land."""

import json

import pytest
import torch

import ninet
import ninet.train
from ninet.train import TrainConfig, Trainer
from ninet.train.run_dir import BEST, LAST, STATE
from tests.conftest import VARIANTS


def tiny(tmp_path, variant="arl-ndp", **values):
    base = dict(model=ninet.get_config(variant, width=0.125, max_disp=64), data="synth:8@64x128", crop=(64, 128),
                batch_size=2, steps=3, precision="fp32", device="cpu", val_count=1, log_every=1, checkpoint_every=100,
                out=str(tmp_path), name="run")  # fmt: skip
    return TrainConfig(**{**base, **values})


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_trains_three_steps(tmp_path, variant):
    result = Trainer(tiny(tmp_path, variant=variant)).fit()
    assert result.status == "completed" and result.step == 3 and result.skipped_steps == 0
    rows = [json.loads(line) for line in (result.run_dir / "metrics.jsonl").read_text().splitlines()]
    train_rows = [r for r in rows if "loss" in r]
    assert [r["step"] for r in train_rows] == [1, 2, 3] and all(r["loss"] > 0 for r in train_rows)
    assert any(r.get("split") == "val" and r["epe"] is not None for r in rows)
    model, meta = ninet.load_checkpoint(result.run_dir / LAST)
    assert meta["variant"] == variant and meta["step"] == 3 and model.config.width == 0.125


def test_run_folder_contents(tmp_path):
    result = Trainer(tiny(tmp_path)).fit()
    names = {p.name for p in result.run_dir.iterdir()}
    assert {"config.json", "metrics.jsonl", LAST, BEST, STATE, "training_curves.png", "val_prediction.png"} <= names
    config = json.loads((result.run_dir / "config.json").read_text())
    model = config["train"]["model"]
    assert model["name"] == "arl-ndp" and model["width"] == 0.125 and model["max_disp"] == 64 and config["total_steps"] == 3
    assert "model" not in ninet.read_metadata(result.run_dir / LAST)["train"]  # the checkpoint's "config" is the model
    assert not [p for p in result.run_dir.iterdir() if p.name.endswith(".tmp")]


def _weights(path):
    return ninet.checkpoint.read_tensors(path)


def test_resume_matches_an_uninterrupted_run(tmp_path):
    straight = Trainer(tiny(tmp_path / "a", steps=6)).fit()
    interrupted = Trainer(tiny(tmp_path / "b", steps=6))
    interrupted.events.stepped = lambda row: setattr(interrupted, "stop_requested", row["step"] >= 3)  # mid-epoch
    first = interrupted.fit()
    assert first.status == "interrupted" and first.step == 3
    resumed = ninet.train.run(first.run_dir)  # the one entry: a run folder resumes with its saved config
    assert resumed.step == 6
    a, b = _weights(straight.run_dir / LAST), _weights(resumed.run_dir / LAST)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    losses = lambda run: [r["loss"] for r in map(json.loads, (run / "metrics.jsonl").read_text().splitlines()) if "loss" in r]  # noqa: E731
    assert losses(straight.run_dir) == losses(resumed.run_dir)


def test_normal_pretraining_leaves_the_disparity_path_alone(tmp_path):
    trainer = Trainer(tiny(tmp_path, steps=2, normal_fraction=0.5, variant="r"))
    head = trainer.model.head.conv.weight.detach().clone()
    normal = trainer.model.normal_net.head.weight.detach().clone()
    trainer.config.steps = 1
    trainer.schedule = type(trainer.schedule).build(2, trainer.schedule.steps_per_epoch, 1e-3, 0.5, (), ())
    batches = iter(torch.utils.data.DataLoader(
        __import__("ninet.train.sampler", fromlist=["EpochIndexed"]).EpochIndexed(trainer.train_set), batch_size=2,
        sampler=trainer.sampler, collate_fn=__import__("ninet.data.sample", fromlist=["collate"]).collate))  # fmt: skip
    row = trainer._train_step(next(batches))
    assert row["phase"] == "normal"
    assert torch.equal(trainer.model.head.conv.weight, head)  # no disparity loss in the normal phase
    assert not torch.equal(trainer.model.normal_net.head.weight, normal)


def poison_the_second_loss(monkeypatch) -> None:
    """The trainer's second loss (step 2) becomes NaN; every other step is left as it is."""
    import ninet.train.trainer as trainer_module

    real = trainer_module.NINetLoss.forward
    calls = {"n": 0}

    def poisoned(self, output, batch):
        terms = real(self, output, batch)
        calls["n"] += 1
        if calls["n"] == 2:
            terms.total = terms.total * float("nan")
        return terms

    monkeypatch.setattr(trainer_module.NINetLoss, "forward", poisoned)


def test_nan_steps_are_skipped_and_never_reach_the_weights(tmp_path, monkeypatch):
    poison_the_second_loss(monkeypatch)
    result = Trainer(tiny(tmp_path, steps=3, checkpoint_every=1)).fit()
    assert result.status == "completed" and result.skipped_steps == 1
    weights = _weights(result.run_dir / LAST)
    assert all(torch.isfinite(v).all() for v in weights.values() if v.is_floating_point())


def test_consecutive_bad_steps_stop_the_run(tmp_path, monkeypatch):
    import ninet.train.trainer as trainer_module

    def always_nan(self, output, batch):
        terms = real(self, output, batch)
        terms.total = terms.total * float("inf")
        return terms

    real = trainer_module.NINetLoss.forward
    monkeypatch.setattr(trainer_module.NINetLoss, "forward", always_nan)
    trainer = Trainer(tiny(tmp_path, steps=10, max_bad_steps=3))
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    result = trainer.fit()
    assert result.status == "diverged" and result.skipped_steps == 3 and "3 consecutive bad steps" in result.message
    assert all(torch.equal(before[k], v) for k, v in trainer.model.state_dict().items())
    assert not (result.run_dir / LAST).exists()  # nothing poisoned was written


def test_bf16_channels_last_step(tmp_path):
    result = Trainer(tiny(tmp_path, precision="bf16", steps=2)).fit()
    assert result.status == "completed" and result.info["precision"] == "bf16"


def test_stop_request_writes_a_checkpoint(tmp_path):
    trainer = Trainer(tiny(tmp_path, steps=5))
    trainer.events.stepped = lambda row: setattr(trainer, "stop_requested", row["step"] >= 2)
    result = trainer.fit()
    assert result.status == "interrupted" and result.step == 2 and "ninet train --resume" in result.message
    assert ninet.load_checkpoint(result.run_dir / LAST)[1]["step"] == 2


def test_data_workers_leave_stop_signals_to_the_main_process():
    """A scheduler's SIGTERM reaches the whole process group: a worker must survive it so that the main
    process can checkpoint at the next step (it once killed the worker and crashed the run)."""
    import subprocess
    import sys

    code = ("import os, signal; from ninet.train.trainer import _worker_ignores_stop_signals as f; f(0); "
            "os.kill(os.getpid(), signal.SIGTERM); os.kill(os.getpid(), signal.SIGINT); print('alive')")  # fmt: skip
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "alive"


def test_every_step_is_reported_and_metrics_every_log_interval(tmp_path):
    trainer = Trainer(tiny(tmp_path, steps=3, log_every=2))
    advanced, stepped = [], []
    trainer.events.advanced = advanced.append
    trainer.events.stepped = lambda row: stepped.append(row["step"])
    trainer.fit()
    assert advanced == [1, 2, 3] and stepped == [2, 3]  # the last step is always logged


def test_a_failed_run_removes_only_a_folder_it_created(tmp_path, monkeypatch):
    from ninet.errors import DataError

    def corrupt(self, batch):
        raise DataError("a corrupt pair")

    monkeypatch.setattr(Trainer, "_train_step", corrupt)
    fresh = Trainer(tiny(tmp_path, name="fresh"))
    assert fresh.run.path.is_dir()  # created once everything was set up
    with pytest.raises(DataError):
        fresh.fit()
    assert not fresh.run.path.exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(DataError):
        Trainer(tiny(tmp_path), run_path=mine).fit()
    assert (mine / "notes.txt").read_text() == "keep" and (mine / "config.json").exists()


def test_freeze_bn_keeps_the_running_statistics_and_trains_the_rest(tmp_path):
    start = tmp_path / "start.safetensors"
    torch.manual_seed(0)
    ninet.save_checkpoint(start, ninet.create_model("arl-ndp", width=0.125, max_disp=64))
    before = ninet.checkpoint.read_tensors(start)
    runs = {}
    for frozen in (True, False):
        config = tiny(tmp_path, steps=1, init_checkpoint=str(start), freeze_bn=frozen, name=f"frozen-{frozen}")
        runs[frozen] = ninet.checkpoint.read_tensors(Trainer(config).fit().run_dir / LAST)
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    assert stats and all(torch.equal(runs[True][k], before[k]) for k in stats)  # frozen: as the checkpoint brought them
    assert any(not torch.equal(runs[False][k], before[k]) for k in stats)  # not frozen: batch statistics moved them
    convs = [k for k in before if k.endswith("conv1.weight")]
    assert any(not torch.equal(runs[True][k], before[k]) for k in convs)  # the weights still trained


def test_lr_scale_gives_a_module_its_own_learning_rate(tmp_path):
    trainer = Trainer(tiny(tmp_path, steps=1, lr=1e-3, lr_scale={"confidence": 10.0}))
    trainer.fit()
    rest, confidence = trainer.optimizer.param_groups
    assert rest["lr"] == pytest.approx(1e-3) and confidence["lr"] == pytest.approx(1e-2)
    names = {id(p): n for n, p in trainer.model.named_parameters()}
    assert confidence["params"] and all(names[id(p)].startswith("confidence.") for p in confidence["params"])
    assert not any(names[id(p)].startswith("confidence.") for p in rest["params"])
