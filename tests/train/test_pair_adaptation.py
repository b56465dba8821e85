"""Test-time adaptation: steps on the pair lower its self-supervised loss, and the loaded weights come back."""

import numpy as np
import pytest
import torch

import ninet
from ninet.errors import ConfigError
from ninet.predict import NetworkPredictor
from ninet.predict.sgbm import SGBMPredictor
from ninet.train.pair_adaptation import MAX_CROP, AdaptingPredictor, _centre_crop
from ninet.train.self_supervised import photometric_loss, smoothness_loss
from ninet_cli.main import main
from tests.cli.test_infer import _pair


def textured_pair(shift=6, h=64, w=128, seed=0):
    rng = np.random.default_rng(seed)
    scene = rng.integers(0, 256, (h // 2, (w + shift) // 2 + 1, 3), dtype=np.uint8).repeat(2, 0).repeat(2, 1)
    return np.ascontiguousarray(scene[:h, :w]), np.ascontiguousarray(scene[:h, shift : shift + w])


def tiny_predictor():
    torch.manual_seed(0)
    return NetworkPredictor(ninet.create_model("ndp", width=0.125, max_disp=32).eval(), "tiny", device="cpu", precision="fp32")


def test_steps_lower_the_pairs_loss_and_the_loaded_weights_come_back():
    left, right = textured_pair()
    plain = tiny_predictor()
    before = {k: v.clone() for k, v in plain.model.state_dict().items()}
    want = plain.predict(left, right).disparity
    adapting = AdaptingPredictor(tiny_predictor(), steps=8, lr=1e-3)
    got = adapting.predict(left, right).disparity
    assert not np.array_equal(got, want)  # the adapted weights predicted it
    after = adapting.predictor.model.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # … and went back
    np.testing.assert_array_equal(adapting.predictor.predict(left, right).disparity, want)
    log = adapting.log
    assert len(log.step_seconds) == 8 and log.last_loss[0] < log.first_loss[0]


def test_the_loss_is_the_weighted_photometric_and_smoothness_terms():
    left, right = textured_pair()
    adapting = AdaptingPredictor(tiny_predictor(), steps=1, photometric=2.0, smoothness=0.5)
    l, r = (adapting.predictor._to_tensor(a) for a in (left, right))
    with torch.no_grad():
        d = adapting.predictor.model(l, r).disparity.float()
        want = 2.0 * photometric_loss(l, r, d) + 0.5 * smoothness_loss(d, l)
        assert adapting.loss(l, r).item() == pytest.approx(want.item(), rel=1e-6)


def test_the_centre_crop_bounds_the_adaptation_size():
    image = torch.arange(1000 * 900, dtype=torch.float32).view(1, 1, 1000, 900).expand(1, 3, 1000, 900)
    crop = _centre_crop(image)
    assert tuple(crop.shape[-2:]) == MAX_CROP
    top, left = (1000 - MAX_CROP[0]) // 2, (900 - MAX_CROP[1]) // 2
    assert crop[0, 0, 0, 0].item() == top * 900 + left
    assert _centre_crop(image[..., :50, :60]).shape[-2:] == (50, 60)


def test_only_the_network_backend_adapts_and_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="network backend"):
        AdaptingPredictor(SGBMPredictor(), steps=2)
    with pytest.raises(ConfigError, match="at least 1 step"):
        AdaptingPredictor(tiny_predictor(), steps=0)


def test_infer_adapt_prints_the_time_per_step(tmp_path, capsys):
    _pair(tmp_path / "in", "a", size=(64, 128))
    checkpoint = ninet.save_checkpoint(tmp_path / "tiny.safetensors", ninet.create_model("ndp", width=0.125, max_disp=32))
    args = ["infer", str(tmp_path / "in/left/a.png"), str(tmp_path / "in/right/a.png"), "-o", str(tmp_path / "out"),
            "--checkpoint", str(checkpoint), "--precision", "fp32", "--adapt", "2"]  # fmt: skip
    assert main(args) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "adapted 2 steps per pair: median" in printed and "s/step" in printed
    assert (tmp_path / "out" / "disp.npy").is_file()
