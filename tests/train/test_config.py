"""A run's config: the network carried whole, saved and read back, and run folders of the earlier layout."""

import dataclasses
import json

import pytest

from ninet.config import LEGACY_DEFAULTS
from ninet.errors import ConfigError
from ninet.registry import get_config
from ninet.train.config import TrainConfig

#: a config.json as ninet 0.1.0 wrote it (abridged): the network as variant + width + max_disp +
#: model_overrides in "train", and the resolved network config beside it in "model"
OLD_LAYOUT = {
    "train": {"variant": "r", "width": 0.125, "model_overrides": {"propagation_iterations": 2}, "max_disp": 64,
              "data": "synth:4@64x128", "steps": 2, "batch_size": 2, "crop": [64, 128], "precision": "fp32",
              "device": "cpu", "out": "runs", "name": "old"},  # fmt: skip
    "model": {"name": "r", "paper_row": "R", "description": "baseline + the surface-normal sub-net feeding normals to the residual stage",
              "normal_branch": True, "attention": False, "dynamic_filtering": False, "propagation": "none", "max_disp": 64,
              "width": 0.125, "propagation_iterations": 2},  # fmt: skip
    "precision": "fp32",
    "total_steps": 2,
}


def test_the_model_config_round_trips_whole(tmp_path):
    config = TrainConfig(model=get_config("ldp", width=0.5, max_disp=96, propagation_iterations=3), steps=7, crop=(128, 256))
    config.save(tmp_path / "config.json", total_steps=7)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["train"]["model"]["max_disp"] == 96 and "max_disp" not in {k for k in saved["train"] if k != "model"}
    back = TrainConfig.load(tmp_path / "config.json")
    assert dataclasses.replace(back, loss={}) == config and back.model.propagation_iterations == 3 and back.crop == (128, 256)
    assert back.loss_weights() == config.loss_weights() and back.loss_weights().max_disp == 96.0


def test_a_resumed_run_keeps_the_loss_weights_it_started_with(tmp_path):
    config = TrainConfig(model=get_config("ldp", width=0.5, max_disp=96), steps=7, crop=(128, 256), loss={"photometric": 1.0})
    config.save(tmp_path / "config.json")
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["train"]["loss"] == {"photometric": 1.0}  # what was asked for, as given
    assert saved["loss_weights"]["photometric"] == 1.0 and saved["loss_weights"]["normal"] == 50.0
    # a default that changed after the run started (confidence_log did): the run keeps its own
    saved["loss_weights"]["confidence_log"] = False
    (tmp_path / "config.json").write_text(json.dumps(saved))
    weights = TrainConfig.load(tmp_path / "config.json").loss_weights()
    assert weights.confidence_log is False and weights.photometric == 1.0 and weights.scales == (1.0, 0.8, 0.8, 0.6)


def test_the_default_model_is_lite_arl_ndp():
    assert TrainConfig().model == get_config("arl-ndp")


@pytest.mark.parametrize("with_model", [True, False])
def test_a_run_folder_of_the_earlier_layout_still_loads(tmp_path, with_model):
    layout = OLD_LAYOUT if with_model else {k: v for k, v in OLD_LAYOUT.items() if k != "model"}
    (tmp_path / "config.json").write_text(json.dumps(layout))
    config = TrainConfig.load(tmp_path / "config.json")
    # the fields that did not exist then keep the behaviour the run was trained with
    expected = get_config("r", width=0.125, max_disp=64, propagation_iterations=2, **LEGACY_DEFAULTS)
    assert config.model == expected and config.steps == 2 and config.crop == (64, 128) and config.name == "old"


@pytest.mark.parametrize(
    "content, words",
    [
        ("{}", "not a ninet run config"),
        ('{"train": {"model": {"propagation": "global"}}}', "propagation must be one of"),
        ('{"train": {"variant": "nope"}}', "unknown variant 'nope'"),
        ("[1]", "not a ninet run config"),
    ],
)
def test_a_bad_config_json_is_one_error_naming_the_file(tmp_path, content, words):
    path = tmp_path / "config.json"
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        TrainConfig.load(path)
    assert str(info.value).startswith(f"{path}: ") and words in str(info.value)


def test_the_model_must_be_a_network_config():
    with pytest.raises(ConfigError, match="must be a NINetConfig"):
        TrainConfig(model="arl-ndp")
