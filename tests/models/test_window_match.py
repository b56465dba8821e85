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
    with pytest.raises(ConfigError, match="needs local_cost_radius > 0"):
        NINetConfig(window_match=True)
    assert NINetConfig(window_match=True, local_cost_radius=2).window_match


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
