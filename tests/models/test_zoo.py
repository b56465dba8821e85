"""Every registered variant: forward/backward at any size, gradients, parameters that follow the flags."""

import pytest
import torch

from ninet import create_model, get_config
from ninet.models.complexity import count_parameters
from ninet.models.ninet import NINet
from ninet.models.residual import ResidualStage
from tests.conftest import VARIANTS

#: parameter-name prefix → the flag that must switch it on
MODULE_FLAGS = {
    "normal_net.": lambda c: c.normal_branch,
    "confidence.": lambda c: c.propagation != "none",
    "propagation.": lambda c: c.propagation != "none",
}


def test_registry_is_table1():
    assert VARIANTS == ["baseline", "r", "rd", "ra", "arl", "ldp", "ndp", "arl-ldp", "arl-ndp"]
    flags = {v: (c.normal_branch, c.attention, c.dynamic_filtering, c.propagation) for v in VARIANTS for c in [get_config(v)]}
    assert flags["baseline"] == (False, False, False, "none")
    assert flags["r"] == (True, False, False, "none")
    assert flags["rd"] == (True, False, True, "none")
    assert flags["ra"] == (True, True, False, "none")
    assert flags["arl"] == (True, True, True, "none")
    assert flags["ldp"] == (True, False, False, "local")
    assert flags["ndp"] == (True, False, False, "nonlocal")
    assert flags["arl-ldp"] == (True, True, True, "local")
    assert flags["arl-ndp"] == (True, True, True, "nonlocal")
    assert all(get_config(v).max_disp == 192 for v in VARIANTS)


@pytest.mark.parametrize("size", [(64, 128), (65, 127)])
@pytest.mark.parametrize("variant", VARIANTS)
def test_forward_backward_any_size(variant, size):
    h, w = size
    model = create_model(variant, max_disp=64)
    config = model.config
    # Zero-initialised output layers (identity start) block gradients to what lies before them;
    # perturb every parameter so the test sees whether each one is wired into the output.
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.02)
    left, right = torch.rand(2, 3, h, w), torch.rand(2, 3, h, w)
    out = model(left, right)
    assert out.disparity.shape == (2, 1, h, w)
    assert [tuple(d.shape[-2:]) for d in out.disparities] == [(-(-h // 2**s), -(-w // 2**s)) for s in range(4)]
    assert torch.equal(out.disparity, out.disparities[0])
    assert torch.all(out.disparity >= 0)
    if config.normal_branch:
        assert out.normals.shape == (2, 3, h, w)
        torch.testing.assert_close(out.normals.norm(dim=1), torch.ones(2, h, w))
        assert len(out.normal_pyramid) == 4
    else:
        assert out.normals is None and out.normal_pyramid is None
    if config.has_confidence:
        assert out.confidence.shape == (2, 1, h, w)
        assert torch.all((out.confidence > 0) & (out.confidence < 1))
    else:
        assert out.confidence is None
    loss = sum(d.mean() for d in out.disparities)
    loss = loss + sum(n.mean() for n in out.normal_pyramid or []) + sum(c.mean() for c in out.confidence_pyramid or [])
    loss.backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not no_grad, f"parameters without gradient: {no_grad[:8]}"
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())


@pytest.mark.parametrize("variant", VARIANTS)
def test_disabled_modules_have_no_parameters(variant):
    model = create_model(variant)
    config = model.config
    names = [n for n, _ in model.named_parameters()]
    for prefix, enabled in MODULE_FLAGS.items():
        assert any(n.startswith(prefix) for n in names) == enabled(config), prefix
    for s in (2, 1, 0):
        stage = model.residual[f"s{s}"]
        assert (stage.attention is not None) == config.attention
        assert (stage.filter is not None) == config.dynamic_filtering
    offsets_out = [m.guidance[-1].out_channels for m in (model.propagation or {}).values()]
    assert offsets_out == {"none": [], "local": [8] * 4, "nonlocal": [24] * 4}[config.propagation]


@pytest.mark.parametrize("width", ["lite", "full"])
def test_parameter_counts_follow_the_flags(width):
    with torch.device("meta"):
        n = {v: count_parameters(create_model(v, width=width)) for v in VARIANTS}
    assert n["baseline"] < n["r"] < n["ra"] < n["arl"] < n["arl-ldp"] < n["arl-ndp"]
    assert n["r"] < n["rd"] < n["arl"]
    assert n["r"] < n["ldp"] < n["ndp"]


def test_full_width_is_paper_sized():
    with torch.device("meta"):
        full = count_parameters(create_model("arl-ndp", width="full"))
        lite = count_parameters(create_model("arl-ndp"))
    assert 140e6 < full < 152e6  # the paper's ≈146 M
    assert 12 < full / lite < 20  # ¼ width ≈ 1/16 of the parameters


def test_fresh_residual_and_propagation_are_identity():
    """A zero-initialised NDP and ARL leave the disparity they receive unchanged."""
    model = create_model("arl-ndp", max_disp=64).eval()
    stage = model.residual["s1"]
    assert isinstance(stage, ResidualStage)
    assert torch.equal(stage(torch.randn(1, 13, 16, 16), torch.randn(1, model.aggregation.feature_channels[2], 16, 16)), torch.zeros(1, 1, 16, 16))
    d = torch.rand(1, 1, 16, 16) * 30
    assert torch.equal(model.propagation["s2"](d, torch.rand(1, 1, 16, 16), torch.randn(1, 12, 16, 16)), d)
    # end to end: every scale's output is the upsampled 1/8 head (no residual, no propagation yet)
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64))
        up = out.disparities[3]
        for s in (2, 1, 0):
            up = torch.relu(torch.nn.functional.interpolate(up, scale_factor=2, mode="bilinear", align_corners=False))
            torch.testing.assert_close(out.disparities[s], up)


def test_options_are_overrides_not_forks():
    base = create_model("arl-ndp")
    variants = {
        "squeezed_volume": create_model("arl-ndp", squeezed_volume=True),
        "separate_normal_encoder": create_model("arl-ndp", separate_normal_encoder=True),
    }
    assert variants["squeezed_volume"].cost_volume.squeezed is not None
    assert variants["separate_normal_encoder"].normal_volume is not None
    for model in variants.values():
        assert isinstance(model, NINet) and count_parameters(model) > count_parameters(base)
    frozen = create_model("arl-ndp", freeze_normal=True)
    assert not any(p.requires_grad for p in frozen.normal_net.parameters())
    two = create_model("ndp", propagation_iterations=2, propagation_fusion=0.3, affinity_normalisation="nlspn")
    assert two.propagation["s0"].iterations == 2 and two.propagation["s0"].fusion == 0.3
    model = create_model("arl-ndp", squeezed_volume=True, separate_normal_encoder=True, max_disp=64).eval()
    out = model(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64))
    assert out.disparity.shape == (1, 1, 64, 64)
