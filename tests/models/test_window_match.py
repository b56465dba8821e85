import math

import pytest
import torch

from ninet.checkpoint import grows
from ninet.config import NINetConfig
from ninet.errors import ConfigError
from ninet.models.window_match import WindowMatch, soft_argmin_offset
from tests.models import grown_from, perturbed_checkpoint, shifted_pair


def test_soft_argmin_offset_matches_a_pixel_loop():
    torch.manual_seed(0)
    radius = 2
    logits = torch.randn(2, 2 * radius + 1, 3, 4) * 3
    got = soft_argmin_offset(logits, radius)
    for n in range(2):
        for y in range(3):
            for x in range(4):
                weights = [math.exp(float(v)) for v in logits[n, :, y, x]]
                expected = sum(w * k for w, k in zip(weights, range(-radius, radius + 1))) / sum(weights)
                assert float(got[n, 0, y, x]) == pytest.approx(expected, rel=1e-5, abs=1e-6)


def test_a_fresh_step_moves_nothing_and_an_open_gate_moves_to_the_windows_winner():
    torch.manual_seed(1)
    step = WindowMatch(radius=3, feature_ch=5, width=0.25)
    cost = torch.rand(1, 7, 4, 6) * 0.2
    cost[:, 5] = 1.0  # the best cosine at k = 5 − 3 = +2 everywhere
    image, features = torch.rand(1, 3, 4, 6), torch.rand(1, 5, 4, 6)
    assert torch.equal(step(cost, image, features), torch.zeros(1, 1, 4, 6))  # Δ and g start at zero
    with torch.no_grad():
        step.gate.bias.fill_(1.0)
        step.sharpness.fill_(200.0)  # β · (1 − 0.2) = 160 nats between the winner and the rest
    torch.testing.assert_close(step(cost, image, features), torch.full((1, 1, 4, 6), 2.0))
    with torch.no_grad():
        step.gate.bias.fill_(0.5)  # half the gate, half the way
    torch.testing.assert_close(step(cost, image, features), torch.full((1, 1, 4, 6), 1.0))


def test_window_match_needs_the_window():
    for key in ("window_match", "coarse_window_match"):
        with pytest.raises(ConfigError, match=f"{key} reads the local cost window: it needs local_cost_radius > 0"):
            NINetConfig(**{key: True})
        assert getattr(NINetConfig(local_cost_radius=2, **{key: True}), key)


def test_a_checkpoint_without_the_step_grows_into_a_model_with_it(tmp_path):
    model, path = perturbed_checkpoint(tmp_path / "m.safetensors", local_cost_radius=2)
    config = model.config.replace(window_match=True)
    assert grows(model.config, config) and not grows(config, model.config)
    grown = grown_from(path, config, refusal="missing keys")
    left, right = shifted_pair()
    with torch.no_grad():
        assert torch.equal(grown(left, right).disparity, model(left, right).disparity)  # the step adds exactly 0
        for stage in grown.window_match.values():  # an open gate moves the output
            stage.gate.bias.fill_(1.0)
        moved = (model(left, right).disparity - grown(left, right).disparity).abs()
    assert moved.max() > 1e-2


def test_the_coarse_match_grows_into_a_model_with_the_fine_ones_and_moves_d3_by_eight_pixels_a_step(tmp_path):
    model, path = perturbed_checkpoint(tmp_path / "m.safetensors", local_cost_radius=2, window_match=True)
    config = model.config.replace(coarse_window_match=True)
    assert grows(model.config, config) and not grows(config, model.config)
    grown = grown_from(path, config, refusal=r"9 missing keys \(window_match\.\* ×9\)")
    assert sorted(grown.window_match) == ["s0", "s1", "s2", "s3"]
    left, right = shifted_pair()
    with torch.no_grad():
        before, at_start = model.pipeline(left, right)[0], grown.pipeline(left, right)[0]
        assert all(torch.equal(a, b) for a, b in zip(at_start, before))  # the new step adds exactly 0
        coarse = grown.window_match["s3"]
        coarse.gate.bias.fill_(1.0)
        coarse.sharpness.fill_(0.0)  # p uniform over k = −2 … 2: Σ p_k k = 0, d_3 unchanged
        torch.testing.assert_close(grown.pipeline(left, right)[0][3], before[3], rtol=0, atol=1e-5)
        coarse.logits.bias.copy_(torch.tensor([0.0, 0.0, 0.0, 0.0, 100.0]))  # all the weight on k = +2
        grown.propagation = None  # d_3 as the match leaves it, before NDP
        model.propagation = None
        moved = grown.pipeline(left, right)[0][3] - model.pipeline(left, right)[0][3]
    torch.testing.assert_close(moved, torch.full_like(moved, 16.0))  # 2 pixels of 1/8 = 16 full-resolution pixels


def test_a_model_with_only_the_coarse_match_has_no_fine_ones():
    import ninet

    model = ninet.create_model("arl-ndp", max_disp=64, local_cost_radius=1, coarse_window_match=True)
    assert sorted(model.window_match) == ["s3"] and model.matches(3) and not model.matches(0)


def test_growing_refuses_a_second_change_of_the_weights_shapes():
    stored = NINetConfig(local_cost_radius=2, max_disp=64, width=0.25)
    assert grows(stored, stored.replace(window_match=True, propagation_clamp=False))  # a field that keeps the weights
    with pytest.raises(ConfigError, match="window_match grows the checkpoint, but other options change the shapes of"):
        grows(stored, stored.replace(window_match=True, width=0.5))  # the wider layers would load zero-padded


@pytest.mark.parametrize("steps, gate", [(1, 1.0), (3, 0.7)], ids=["one-step", "three-steps"])
def test_the_coarse_match_reads_the_head_against_the_1_8_window(steps, gate):
    import ninet
    from ninet.models.local_cost import local_correlation

    model = ninet.create_model("arl-ndp", max_disp=64, local_cost_radius=2, coarse_window_match=True,
                               window_match_steps=f"1,1,1,{steps}").eval()  # fmt: skip
    model.propagation = None  # d_3 as the match leaves it
    coarse = model.window_match["s3"]
    left, right = shifted_pair()
    with torch.no_grad():
        coarse.gate.bias.fill_(gate)
        coarse.sharpness.fill_(50.0)
        ln, rn = model.normalise(left), model.normalise(right)
        volume, fl, fr = model.cost_volume(ln, rn)
        features = model.aggregation(volume, fl.conv2, fl.conv1, ln)
        expected = model.head(features[0])  # the U-Net's 1/8 output comes first
        for _ in range(steps):  # d ← ReLU(d + 8 · g · Σ p_k k), the window read afresh at each d
            window = local_correlation(fl.conv3, fr.conv3, expected / 8, 2)  # cosines at d/8 + k, k = −2 … 2
            offset = (torch.softmax(50.0 * window, 1) * torch.arange(-2.0, 3.0).view(1, -1, 1, 1)).sum(1, keepdim=True)
            expected = torch.relu(expected + 8 * gate * offset)
        torch.testing.assert_close(model.pipeline(ln, rn)[0][3], expected, rtol=1e-5, atol=1e-4)


def test_reinit_restores_a_step_that_moves_nothing():
    from ninet.train.reinit import reinitialise

    step = WindowMatch(radius=2, feature_ch=4, width=0.25)
    with torch.no_grad():
        for p in step.parameters():
            p.add_(1.0)
    reinitialise(torch.nn.ModuleDict({"window_match": step}), ["window_match"])
    assert step.sharpness.item() == 10.0
    cost, image, features = torch.rand(1, 5, 3, 4), torch.rand(1, 3, 3, 4), torch.rand(1, 4, 3, 4)
    assert torch.equal(step(cost, image, features), torch.zeros(1, 1, 3, 4))


def test_window_match_steps_keep_the_weights_and_are_checked(tmp_path):
    from ninet.checkpoint import load_checkpoint

    model, path = perturbed_checkpoint(tmp_path / "m.safetensors", local_cost_radius=2, window_match=True)
    repeated, _ = load_checkpoint(path, window_match_steps="4,1,2,1")  # a strict load: no weight changes shape
    assert repeated.config.window_match_step_counts == (4, 1, 2, 1) and not grows(model.config, repeated.config)
    left, right = shifted_pair()
    with torch.no_grad():
        for stage in (model.window_match["s0"], repeated.window_match["s0"]):
            stage.gate.bias.fill_(1.0)
        assert not torch.equal(repeated(left, right).disparity, model(left, right).disparity)
    for bad in ("1,1,1", "0,1,1,1", "1,1,1,17", "a,b,c,d"):
        with pytest.raises(ConfigError, match=f"window_match_steps must be four integers in 1…16.*got '{bad}'"):
            NINetConfig(window_match_steps=bad)
    with pytest.raises(ConfigError, match="repeats scale 3's window match: it needs coarse_window_match = true"):
        NINetConfig(local_cost_radius=2, window_match=True, window_match_steps="1,1,1,2")
    with pytest.raises(ConfigError, match="repeats scale 0's window match: it needs window_match = true"):
        NINetConfig(window_match_steps="2,1,1,1")
