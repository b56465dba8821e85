import pytest

from ninet.errors import ConfigError
from ninet.train.config import TrainConfig
from ninet.train.sampler import ResumableSampler
from ninet.train.schedule import Schedule


def test_paper_schedule_in_epochs():
    # 190 "epochs" of 1 step: 40 normal, then lr 1e-3 → 4e-4 (20) → 1e-4 (40) → 4e-5 (100) of the joint 150
    config = TrainConfig.with_preset("sceneflow")
    s = Schedule.build(190, 1, config.lr, config.normal_fraction, config.milestones, config.lr_factors)
    assert s.normal_steps == 40 and s.phase(39) == "normal" and s.phase(40) == "joint"
    assert s.milestones == (60, 80, 140)
    assert [s.lr(t) for t in (40, 59, 60, 79, 80, 139, 140, 189)] == pytest.approx([1e-3, 1e-3, 4e-4, 4e-4, 1e-4, 1e-4, 4e-5, 4e-5])


def test_shorter_runs_keep_the_shape():
    config = TrainConfig.with_preset("sceneflow", steps=1900)
    s = Schedule.build(1900, 100, config.lr, config.normal_fraction, config.milestones, config.lr_factors)
    assert s.normal_steps == 400 and s.milestones == (600, 800, 1400)
    assert config.batch_size == 8 and config.crop == (320, 640) and config.epochs is None
    assert TrainConfig.with_preset("sceneflow", batch_size=2).batch_size == 2  # explicit values win


def test_warmup_ramps_the_first_steps_linearly():
    # warm-up 4 of 10 steps, one milestone at half the run (× 0.1): 1/4, 2/4, 3/4, 4/4 of 1e-3, then 1e-3 until step 5
    s = Schedule.build(10, 10, 1e-3, 0.0, (0.5,), (0.1,), warmup_steps=4)
    assert [s.lr(t) for t in range(7)] == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3, 1e-4, 1e-4])
    assert Schedule.build(10, 10, 1e-3, 0.0, (), ()).lr(0) == 1e-3  # none by default
    with pytest.raises(ConfigError, match="--warmup"):
        TrainConfig(warmup=-1)


def test_epoch_ends():
    s = Schedule.build(10, 4, 1e-3, 0.0, (), ())
    assert [t for t in range(10) if s.is_epoch_end(t)] == [3, 7] and s.epoch(4) == 1


@pytest.mark.parametrize("values", [{"crop": (100, 200)}, {"precision": "fp8"}, {"device": "tpu"}, {"steps": 0}])
def test_bad_config(values):
    with pytest.raises(ConfigError):
        TrainConfig(**values)


def test_unknown_preset():
    with pytest.raises(ConfigError, match="presets: sceneflow"):
        TrainConfig.with_preset("imagenet")


def test_sampler_resumes_the_same_sequence():
    full = ResumableSampler(10, 2, seed=3)
    it = iter(full)
    sequence = [next(it) for _ in range(14)]  # 1¾ epochs of 4 batches of 2 (10 // 2 … 5 batches: 10 samples)
    resumed = ResumableSampler(10, 2, seed=3)
    resumed.set_position(epoch=sequence[6][0], batch=3)
    it = iter(resumed)
    assert [next(it) for _ in range(8)] == sequence[6:14]
    assert sorted(i for e, i in sequence[:10]) == list(range(10))  # one epoch covers every sample once


def test_sampler_shards_ranks_like_a_global_batch():
    single = ResumableSampler(12, 4, seed=1).epoch_order(0)
    ranks = [ResumableSampler(12, 2, seed=1, rank=r, world=2).epoch_order(0) for r in (0, 1)]
    assert sorted(ranks[0] + ranks[1]) == sorted(single)
    for b in range(3):  # global batch b = the two ranks' batch b
        assert sorted(ranks[0][2 * b : 2 * b + 2] + ranks[1][2 * b : 2 * b + 2]) == sorted(single[4 * b : 4 * b + 4])


def test_parameter_groups_scale_the_named_modules_only():
    from torch import nn

    from ninet.train.schedule import parameter_groups

    model = nn.Sequential(nn.Linear(2, 3), nn.Linear(3, 1))  # parameters "0.weight", "0.bias", "1.weight", "1.bias"
    rest, scaled = parameter_groups(model, {"1": 20.0})
    assert rest["lr_scale"] == 1.0 and scaled["lr_scale"] == 20.0
    assert [p is q for p, q in zip(scaled["params"], model[1].parameters())] == [True, True]
    assert [p is q for p, q in zip(rest["params"], model[0].parameters())] == [True, True]
    assert len(parameter_groups(model, {})) == 1 and len(parameter_groups(model, {})[0]["params"]) == 4
    with pytest.raises(ConfigError, match="--lr-scale window_match: no parameter .* top-level modules: 0, 1"):
        parameter_groups(model, {"window_match": 2.0})
    with pytest.raises(ConfigError, match="already scaled"):
        parameter_groups(model, {"1": 2.0, "1.weight": 3.0})
    with pytest.raises(ConfigError, match="--lr-scale x=0"):
        TrainConfig(lr_scale={"x": 0})
